# The README's two commands: `make demo` (the main job on the built-in sample) and
# `make test` (the whole suite). Both create and fill the virtual environment first.
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= out/demo

.PHONY: demo test bench bench-synthetic extension lint clean

$(VENV)/.installed: pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $@

# The tracker's loops compiled ahead of time, so that a job starts without numba (about half a
# minute; again when a file that declares loops changes). Where it cannot be done (no C
# compiler) make goes on and numba's JIT does the work.
$(VENV)/.loops: $(VENV)/.installed $(wildcard liptrack/analysis/*.py) liptrack/loop/feedback.py
	-$(VENV)/bin/liptrack build-loops
	touch $@

demo: $(VENV)/.loops
	$(VENV)/bin/liptrack demo --out $(OUT)

test: $(VENV)/.loops
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(VENV)/bin/lint-imports
	$(PY) -m pytest

bench: $(VENV)/.loops
	$(PY) scripts/benchmark_corpus.py --mirrored --turned 20 --reduced 0.5
	$(PY) scripts/benchmark_feedback_real.py
	$(PY) scripts/benchmark_tracker.py
	$(PY) scripts/benchmark_faps.py
	$(PY) scripts/benchmark_bake.py
	$(PY) scripts/benchmark_blender.py
	$(PY) scripts/benchmark_live.py
	$(PY) scripts/benchmark_job.py
	$(PY) scripts/benchmark_hostile.py

bench-synthetic: $(VENV)/.loops
	$(PY) scripts/benchmark_synthetic.py
	$(PY) scripts/benchmark_feedback.py

clean:
	rm -rf $(VENV) out

# The Blender extension: one zip per platform (linux-x64, windows-x64, macos-arm64, macos-x64)
# in build/, each validated by Blender's own extension tool.
extension: $(VENV)/.installed
	$(PY) scripts/build_extension.py

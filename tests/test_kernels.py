"""The chain's loops (liptrack/analysis/kernels.py) give the same track interpreted, built ahead of
time and compiled by numba's JIT, so a photo and a clip are tracked by one chain however a process
runs its loops; the built ones start without numba and are never given types they were not built for."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from liptrack.analysis import kernels

#: 40 frames of a clip tracked, then checked by the feedback loop: the chain's and the loop's JSON.
TRACK = """
import json, sys
from liptrack.analysis import kernels
from liptrack.io.footage import open_footage
from liptrack.analysis.tracker import Tracker, compile_loops

from liptrack.loop.feedback import FeedbackLoop

def track():
    tracker = Tracker(fps=25.0)
    frames = [f for f in open_footage(sys.argv[1]) if f.index < 40]
    results = [tracker.track(f.image, f.index, f.time) for f in frames]
    chain = [r.to_json() for r in results]
    loop = FeedbackLoop(frames[0].image.shape[1], frames[0].image.shape[0])
    checked = []
    for f, r in zip(frames, results):
        checked += [done.to_json() for _, done in loop.push(f.image, r)]
    checked += [done.to_json() for _, done in loop.finish()]
    return chain, checked
"""

SAME_TRACK = (
    TRACK
    + """
assert not kernels.compiled()
plain, plain_checked = track()
compile_loops()
assert kernels.compiled()
chain, checked = track()
print(json.dumps({"same": plain == chain, "same_checked": plain_checked == checked, "frames": len(plain),
                  "tracked": sum(f["status"] != "lost" for f in plain),
                  "checked": sum(f.get("feedback") is not None for f in checked)}))
"""
)


def test_interpreted_and_compiled_loops_track_the_same(carphone):
    """40 carphone frames (first sight, then tracking) and the feedback loop's check of
    them, each loop interpreted and then compiled in one fresh process: the same JSON, to
    the last digit."""
    out = subprocess.run([sys.executable, "-c", SAME_TRACK, str(carphone)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["frames"] == 40 and result["tracked"] >= 35
    assert result["checked"] >= 20  # the loop checked frames, after its neutral
    assert result["same"] and result["same_checked"]


#: In a fresh process: which loops the chain calls from Python the built module lacks (all of
#: them when there is none). A module built from other code (a loop edited since) lacks some.
MISSING_EXPORTS = """
import importlib, json
from liptrack.analysis import kernels
for name in kernels.KERNEL_MODULES:
    importlib.import_module(name)
module = kernels._built()
print(json.dumps([f.__name__ for f in kernels._argument_types
                  if module is None or not hasattr(module, kernels._export_name(f))]))
"""


def _missing_exports() -> list[str]:
    out = subprocess.run([sys.executable, "-c", MISSING_EXPORTS], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def built_loops() -> None:
    """The built module as make builds it after installing, every loop in it as the code is
    now (built here if it is missing or was built from other code, as after an edit without
    make); the tests of it are skipped only where no C compiler can build it. (Checked in
    fresh processes: a process cannot load an extension module again.)"""
    if _missing_exports():
        if shutil.which("cc") is None and shutil.which("gcc") is None:
            pytest.skip("no C compiler here: the loops cannot be built (numba's JIT runs them)")
        subprocess.run([sys.executable, "-m", "liptrack", "build-loops"], check=True, capture_output=True)


def test_short_jobs_run_interpreted_unless_the_loops_are_built():
    built = kernels._built() is not None
    assert kernels.worth_compiling(1) == built and kernels.worth_compiling(2) == built
    assert kernels.worth_compiling(kernels.COMPILE_FROM_FRAMES) and kernels.worth_compiling(None)


BUILT_AND_JIT = (
    TRACK
    + """
compile_loops()
mode = kernels.mode()
built = track()
state = {"mode": mode, "numba": "numba" in sys.modules, "fallbacks": list(kernels.fallbacks)}
kernels._use_jit()
jit = track()
print(json.dumps({**state, "same": built == jit, "frames": len(built[0]), "jit": kernels.mode()}))
"""
)


def test_built_and_jit_loops_track_the_same(carphone, built_loops):
    """40 carphone frames tracked and checked by the loop with the built loops (numba not
    even imported, no loop given other types than it was built for), then with numba's JIT
    in the same process: the same JSON, to the last digit."""
    out = subprocess.run([sys.executable, "-c", BUILT_AND_JIT, str(carphone)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["mode"] == "built" and not result["numba"] and result["fallbacks"] == []
    assert result["frames"] == 40 and result["jit"] == "jit"
    assert result["same"]


OTHER_TYPES = """
import json, sys
import numpy as np
from liptrack.analysis import kernels, tracker
plain = tracker._lip_profiles
mask = np.zeros((12, 20), bool)
mask[3:9, 2:17] = True
mask[2, 8:12] = True
expected = [a.tolist() if hasattr(a, "tolist") else a for a in plain(mask, 2, 16)]
kernels.compile_kernels()
assert kernels.mode() == "built"
same_types = tracker._lip_profiles(mask, 2, 16)
assert kernels.fallbacks == []
# uint8 where the loop was built for bool: to the JIT
other = tracker._lip_profiles(mask.astype(np.uint8), 2, 16)
print(json.dumps({
    "same": [a.tolist() if hasattr(a, "tolist") else a for a in same_types] == expected,
    "other": [a.tolist() if hasattr(a, "tolist") else a for a in other] == expected,
    "fallbacks": kernels.fallbacks, "mode": kernels.mode()}))
"""


def test_a_built_loop_given_other_types_moves_to_the_jit(built_loops):
    """The built code reads its arguments' memory as the types it was built for (a uint8
    mask read as bool would be garbage or a crash): other types go to numba's JIT, which
    compiles them as it always did, with the same answer."""
    out = subprocess.run([sys.executable, "-c", OTHER_TYPES], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["same"] and result["other"]
    assert result["fallbacks"] == ["liptrack.analysis.tracker._lip_profiles"] and result["mode"] == "jit"


def _function(source: str, **scope):
    namespace = {"__name__": "liptrack.analysis.example", **scope}
    exec(source, namespace)
    return namespace["f"]


def test_a_loop_changed_since_the_build_is_not_taken_from_it(built_loops):
    """A loop's export is named by a fingerprint of what numba compiles: its code, its
    constants and the module constants it reads (numba freezes those). Change any and the
    built module holds no export by that name, so the JIT compiles the code as it is."""
    base = _function("def f(a):\n    return a * LIMIT + 1\n", LIMIT=3)
    assert kernels._fingerprint(base) == kernels._fingerprint(
        _function("def f(a):\n    return a * LIMIT + 1\n", LIMIT=3)
    )
    assert kernels._fingerprint(base) != kernels._fingerprint(
        _function("def f(a):\n    return a * LIMIT + 2\n", LIMIT=3)
    )
    assert kernels._fingerprint(base) != kernels._fingerprint(
        _function("def f(a):\n    return a * LIMIT + 1\n", LIMIT=4)
    )
    assert kernels._fingerprint(base) != kernels._fingerprint(
        _function("def f(b):\n    return b * LIMIT + 1\n", LIMIT=3)
    )
    # Every loop the chain calls from Python is in the (fresh) build under its fingerprint.
    assert _missing_exports() == []


def test_kernel_argument_types_are_read_or_refused():
    assert kernels._parse("f4[:, :], i8, UniTuple(i8, 4), b1[:]") == [
        ("array", "float32", 2),
        ("scalar", "i8", 0),
        ("tuple", "i8", 4),
        ("array", "bool", 1),
    ]
    with pytest.raises(ValueError, match="cannot read"):
        kernels._parse("f4[:, :], int")
    with pytest.raises(TypeError, match="2 argument types for 3 arguments"):
        kernels.kernel("f8, f8")(_function("def f(a, b, c):\n    return a + b + c\n"))


def test_a_photo_is_tracked_without_loading_numba(carphone, tmp_path):
    """One picture: numba is never imported (its start is most of a photo's time)."""
    import cv2

    video = cv2.VideoCapture(str(carphone))
    ok, image = video.read()
    assert ok
    cv2.imwrite(str(tmp_path / "face.png"), image)
    script = (
        "import sys; from liptrack.app.cli import main;"
        "code = main(['track', sys.argv[1], '-o', sys.argv[2], '-q']);"
        "print(code, 'numba' in sys.modules, 'pxr' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path / "face.png"), str(tmp_path / "t.json")],
        capture_output=True,
        text=True,
    )
    assert out.stdout.split() == ["0", "False", "False"], out.stderr[-2000:]

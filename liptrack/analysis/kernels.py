"""The chain's loops over pixels and points: compiled for long work, plain Python for a
few frames.

Compiled, these loops run the chain at about 2 ms a frame; interpreted, they cost nothing
to start but 50-300 ms more a frame (the per-pixel loops: the M filter, the Lloyd steps).
A loop is declared with ``@kernel`` (it stays a plain function) and ``compile_kernels()``
swaps every declared loop in its module for a compiled one, once per process, when the work
is long enough to repay it (``worth_compiling``). Compiled two ways, by numba both:

- **built**: ahead of time, into the extension module ``_loops`` beside this file
  (``liptrack build-loops``, which ``make`` runs after installing; about half a minute).
  Loading it costs a millisecond and never imports numba; each loop's arguments are checked
  against the types it was built for (the built code would read other types' memory as its
  own), and a call with others moves the process to numba's JIT.
- **JIT**: numba compiles each loop into its cache on the first run after installing
  (about 10 s) and loads it from there later: about 0.4 s a process to import numba and
  load the loops, most of the wall time of a photo or a short bake. Used where the built
  module is missing or was built from other code (each loop's fingerprint names its export),
  or where the environment says ``LIPTRACK_LOOPS=jit``.

All give the same numbers: the functions use only what numba and Python compute alike
(checked by the tests on real footage).
"""

from __future__ import annotations

import hashlib
import importlib
import os
import re
import sys
import tempfile
import threading
import types
from collections.abc import Callable
from pathlib import Path

import numpy as np

#: Below this many frames a job runs its loops interpreted where they are not built: about
#: 0.4 s of numba's start against 50-300 ms a frame more (measured on the dev photos and
#: clips: a photo 0.32 s interpreted against 0.08 s compiled plus the start; GRID 56 ms a
#: frame more).
COMPILE_FROM_FRAMES = 3

#: The modules that declare loops: a build compiles all of them.
KERNEL_MODULES = (
    "liptrack.analysis.small",
    "liptrack.analysis.kmeans",
    "liptrack.analysis.lipbox",
    "liptrack.analysis.corners",
    "liptrack.analysis.snake",
    "liptrack.analysis.tracker",
    "liptrack.loop.feedback",
)
BUILT_MODULE = "liptrack.analysis._loops"

_declared: list[Callable] = []  # in declaration order: a helper before the loops calling it
_argument_types: dict[Callable, str] = {}  # the loops called from Python -> their arguments
_original: dict[int, Callable] = {}  # id of a swapped-in loop -> the declared function
_lock = threading.RLock()
_mode = "interpreted"  # then "built" or "jit"
_built_module: types.ModuleType | None | bool = False  # False: not looked for yet
#: Loops called with arguments the built module was not built for (the process then runs JIT).
fallbacks: list[str] = []


def kernel(func_or_types: Callable | str) -> Callable:
    """Declare a module-level function numba can compile as one of the chain's loops: bare
    for a helper called only by other loops (compiled into them), or with the types of its
    arguments in numba's notation (``@kernel("f4[:, :], i8")``) for a loop called from
    Python, which the built module exports. The function is returned unchanged and called
    interpreted until compile_kernels() (declared after it, it is compiled at once)."""
    if callable(func_or_types):
        return _declare(func_or_types, None)
    return lambda func: _declare(func, func_or_types)


def _declare(func: Callable, argument_types: str | None) -> Callable:
    with _lock:
        if argument_types is not None:
            # A typo or a missing type fails at import, not at a build or a swap.
            count = len(_parse(argument_types))
            if count != func.__code__.co_argcount:
                raise TypeError(
                    f"{func.__module__}.{func.__name__}: {count} argument types for "
                    f"{func.__code__.co_argcount} arguments"
                )
            _argument_types[func] = argument_types
        _declared.append(func)
        if _mode == "interpreted" or (_mode == "built" and argument_types is None):
            return func
        if _mode == "jit":
            replacement = _jit_one(func)
        else:  # looked up at its first call, when its module (its helpers, constants) is complete

            def replacement(*args):
                with _lock:
                    built = _built_one(func)
                    _swap(func, built)
                return built(*args)

        _original[id(replacement)] = func
        return replacement


def compiled() -> bool:
    """Whether this process runs the loops compiled (built or JIT)."""
    return _mode != "interpreted"


def mode() -> str:
    """How this process runs the loops: 'interpreted', 'built' or 'jit'."""
    return _mode


def worth_compiling(frames: int | None) -> bool:
    """Whether a job of ``frames`` frames (None: unknown or unbounded, as a live stream)
    should compile its loops: always where they are built (loading them costs nothing)."""
    return frames is None or frames >= COMPILE_FROM_FRAMES or _built() is not None


def compile_kernels(warm_up: Callable[[], None] | None = None) -> None:
    """Replace every declared loop in its module by its compiled version: the built one
    where the built module holds every loop as declared now, else numba's JIT, which then
    runs ``warm_up`` (work that calls them all) to load each from numba's cache, or compile
    it there on the first run; without it each loads at its first call. The swap is by
    module attribute, so callers, Python or compiled, find the compiled loop at their next
    call."""
    with _lock:
        if _mode == "interpreted" and not _use_built():
            _use_jit()
    if warm_up is not None and _mode == "jit":
        warm_up()


# -- the built module ------------------------------------------------------------------


def _built() -> types.ModuleType | None:
    """The built extension module, if there is one (looked for once)."""
    global _built_module
    if _built_module is False:
        if os.environ.get("LIPTRACK_LOOPS") == "jit":  # to compare, or to rule the built ones out
            _built_module = None
            return None
        try:
            _built_module = importlib.import_module(BUILT_MODULE)
        except ImportError:
            _built_module = None
    return _built_module  # type: ignore[return-value]


def _use_built() -> bool:
    """Swap in the built loops, if the built module holds every declared loop as it is."""
    global _mode
    module = _built()
    if module is None:
        return False
    exports = {func: getattr(module, _export_name(func), None) for func in _argument_types}
    if any(export is None for export in exports.values()):
        return False
    for func, export in exports.items():
        _swap(func, _checked(func, export))
    _mode = "built"
    return True


def _built_one(func: Callable) -> Callable:
    """The export of ``func`` (a loop with argument types) behind a check of its arguments'
    types; without one (a module built from other code), the JIT at its first call."""
    module = _built()
    return _checked(func, getattr(module, _export_name(func), None) if module is not None else None)


def _checked(func: Callable, export: Callable | None) -> Callable:
    """A function with ``func``'s arguments that calls ``export`` when they have the types
    it was built for, and otherwise (or without an export) moves the process to the JIT and
    calls that. Generated code: the checks are a few type comparisons a call."""
    code = func.__code__
    names = list(code.co_varnames[: code.co_argcount])
    specs = _parse(_argument_types[func])
    env: dict = {"export": export, "ndarray": np.ndarray, "fallback": _fallback(func)}
    tests = []
    for i, (name, (kind, dtype, size)) in enumerate(zip(names, specs, strict=True)):
        if kind == "array":
            env[f"d{i}"] = np.dtype(dtype)
            # (By equality where not the same object: int64 arrays of C's long long, e.g.)
            dtype_differs = f"({name}.dtype is not d{i} and {name}.dtype != d{i})"
            tests.append(f"type({name}) is not ndarray or {dtype_differs} or {name}.ndim != {size}")
        elif kind == "tuple":
            env[f"t{i}"] = _SCALARS[dtype]
            tests.append(
                f"type({name}) is not tuple or len({name}) != {size} or "
                f"any(type(v) not in t{i} for v in {name})"
            )
        else:
            env[f"t{i}"] = _SCALARS[dtype]
            tests.append(f"type({name}) not in t{i}")
    arguments = ", ".join(names)
    condition = "export is None or " + " or ".join(f"({t})" for t in tests)
    source = (
        f"def {func.__name__}({arguments}):\n"
        f"    if {condition}:\n"
        f"        return fallback({arguments})\n"
        f"    return export({arguments})\n"
    )
    exec(compile(source, f"<built {func.__module__}.{func.__name__}>", "exec"), env)
    checked = env[func.__name__]
    checked.__doc__, checked.__wrapped__ = func.__doc__, func
    return checked


def _fallback(func: Callable) -> Callable:
    def run_jit(*args):
        with _lock:
            fallbacks.append(f"{func.__module__}.{func.__name__}")
            if _mode != "jit":
                _use_jit()
        return getattr(sys.modules[func.__module__], func.__name__)(*args)

    return run_jit


#: numba's scalar notation -> the Python and numpy types a built loop takes for it (others,
#: e.g. a float32 scalar for an f8, would have been compiled by numba's JIT as another type).
_SCALARS = {
    "b1": (bool, np.bool_),
    "i4": (np.int32,),
    "i8": (int, np.int64),
    "f4": (np.float32,),
    "f8": (float, np.float64),
}
_TYPE = re.compile(r"\s*(?:(b1|i4|i8|f4|f8)(\[[:, ]*\])?|UniTuple\((b1|i4|i8|f4|f8), *(\d+)\))\s*(?:,|$)")


def _parse(argument_types: str) -> list[tuple[str, str, int]]:
    """(kind, numba scalar, ndim or length) of each argument in a kernel's declaration."""
    specs, at = [], 0
    while at < len(argument_types):
        match = _TYPE.match(argument_types, at)
        if match is None:
            raise ValueError(f"kernel argument types {argument_types!r}: cannot read {argument_types[at:]!r}")
        scalar, dims, tuple_of, length = match.groups()
        if tuple_of is not None:
            specs.append(("tuple", tuple_of, int(length)))
        elif dims is not None:
            specs.append(("array", np.dtype(_SCALARS[scalar][-1]).name, dims.count(":")))
        else:
            specs.append(("scalar", scalar, 0))
        at = match.end()
    return specs


def _export_name(func: Callable) -> str:
    """The name of ``func``'s export in the built module: it names the code it was built
    from (the fingerprint), so a module built from other code is not used."""
    short = func.__module__.rsplit(".", 1)[-1]
    return f"{short}__{func.__name__.lstrip('_')}_{_fingerprint(func)}"


def _fingerprint(func: Callable) -> str:
    """A digest of what numba compiles for ``func``: its bytecode and constants, the loops
    it calls (theirs too), the module constants it reads (numba freezes them), its declared
    argument types, and numpy's version (the built module uses numpy's C interface)."""
    digest = hashlib.sha1(np.__version__.encode())
    declared = {id(f) for f in _declared}
    seen: set[int] = set()

    def add_function(f: Callable) -> None:
        if id(f) in seen:
            return
        seen.add(id(f))
        digest.update(f"{f.__module__}.{f.__name__}:{_argument_types.get(f, '')}".encode())
        add_code(f.__code__, f.__globals__)

    def add_value(value) -> None:
        value = _original.get(id(value), value)
        if id(value) in declared:
            add_function(value)
        elif isinstance(value, np.ndarray):
            digest.update(value.tobytes())
        elif isinstance(value, (bool, int, float, str, tuple)):
            digest.update(repr(value).encode())

    def add_code(code: types.CodeType, scope: dict) -> None:
        digest.update(code.co_code)
        digest.update(repr((code.co_names, code.co_varnames)).encode())
        for const in code.co_consts:
            if isinstance(const, types.CodeType):
                add_code(const, scope)
            else:
                digest.update(repr(const).encode())
        for name in code.co_names:
            value = scope.get(name)
            if isinstance(value, types.ModuleType):  # small.cholesky: the attributes named
                for attribute in code.co_names:
                    add_value(getattr(value, attribute, None))
            else:
                add_value(value)

    add_function(func)
    return digest.hexdigest()[:12]


# -- numba's JIT -----------------------------------------------------------------------


def _use_jit() -> None:
    """Swap every declared loop for numba's JIT version (numba imported now)."""
    global _mode
    _prepare_numba()
    for func in _declared:
        _swap(func, _jit_one(func))
    _mode = "jit"


def _jit_one(func: Callable) -> Callable:
    from numba import njit

    return njit(cache=True)(func)


def _prepare_numba() -> None:
    """Import numba and set up its compiler now rather than at a first call, without the
    modules it looks for and no loop of ours uses: SciPy (numba imports it only to check
    its version) and a BLAS (scipy's: a quarter of a second where scipy is installed)."""
    blocked = [name for name in ("scipy", "scipy.linalg.cython_blas") if name not in sys.modules]
    for name in blocked:
        sys.modules[name] = None  # type: ignore[assignment]  # importing it fails
    try:
        from numba.core.registry import cpu_target

        cpu_target.target_context.refresh()
    finally:
        for name in blocked:
            sys.modules.pop(name, None)


def _swap(func: Callable, replacement: Callable) -> None:
    _original[id(replacement)] = func
    setattr(sys.modules[func.__module__], func.__name__, replacement)


# -- building --------------------------------------------------------------------------


def build(directory: Path | None = None) -> Path:
    """Compile every loop called from Python, with the helpers it calls, ahead of time into
    the extension module ``_loops`` in ``directory`` (default: beside this file), replacing
    any earlier one whole. Returns its path. Needs numba and a C compiler."""
    from numba.core import types as numba_types
    from numba.pycc import CC

    for name in KERNEL_MODULES:
        importlib.import_module(name)
    names = {func: _export_name(func) for func in _argument_types}  # before the swap below
    with _lock:
        if _mode != "jit":
            _use_jit()  # a loop's helpers are numba functions when its export is compiled
    directory = Path(directory) if directory is not None else Path(__file__).parent
    with tempfile.TemporaryDirectory(dir=directory, prefix=".loops-") as scratch:
        cc = CC(BUILT_MODULE.rsplit(".", 1)[-1])
        cc.output_dir = scratch
        cc.verbose = False
        for func, argument_types in _argument_types.items():
            arguments = eval(f"({argument_types},)", vars(numba_types))  # numba's notation
            jitted = getattr(sys.modules[func.__module__], func.__name__)
            jitted.compile(arguments)
            returns = jitted.overloads[arguments].signature.return_type
            cc.export(names[func], returns(*arguments))(func)
        cc.compile()
        (built,) = Path(scratch).glob("_loops*")
        target = directory / built.name
        for old in directory.glob("_loops*"):
            if old.name != built.name:
                old.unlink()
        os.replace(built, target)
    return target

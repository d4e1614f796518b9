"""The chain's loops over pixels and points: compiled (numba) for long work, plain Python
for a few frames.

Compiled, these loops run the chain at about 2 ms a frame; but a process pays about 0.8 s
to import numba and load them from its cache (about 10 s to compile them after installing),
which is most of the wall time of a photo. Interpreted, the same functions cost nothing to
start but 50-300 ms more a frame (the per-pixel loops: the M filter, the Lloyd steps). So
a loop is declared with ``@kernel`` (it stays a plain function), and ``compile_kernels()``
swaps every declared loop in its module for its numba version, once per process, when the
work is long enough to repay it (``worth_compiling``). Both give the same numbers: the functions use only
what numba and Python compute alike (checked by the tests on real footage).
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable

#: Below this many frames a job runs its loops interpreted: about 0.8 s of numba's start
#: against 50-300 ms a frame more (measured on the dev photos and clips: a photo 0.32 s
#: interpreted against 0.08 s compiled plus the start; GRID 56 ms a frame more).
COMPILE_FROM_FRAMES = 3

_declared: list[Callable] = []  # in declaration order: a helper before the loops calling it
_lock = threading.Lock()
_compiled = False


def kernel(func: Callable) -> Callable:
    """Declare ``func`` (a module-level function numba can compile) as one of the chain's
    loops; it is returned unchanged and called interpreted until compile_kernels()."""
    _declared.append(func)
    return func


def compiled() -> bool:
    """Whether this process runs the loops compiled."""
    return _compiled


def worth_compiling(frames: int | None) -> bool:
    """Whether a job of ``frames`` frames (None: unknown or unbounded, as a live stream)
    should compile its loops."""
    return frames is None or frames >= COMPILE_FROM_FRAMES


def compile_kernels(warm_up: Callable[[], None] | None = None) -> None:
    """Replace every declared loop in its module by its numba version, and run ``warm_up``
    (work that calls them all), which loads each from numba's cache or compiles it into it
    on the first run; without it each loads at its first call. The swap is by module
    attribute, so callers, Python or compiled, find the compiled loop at their next call."""
    global _compiled
    with _lock:
        if not _compiled:
            from numba import njit
            from numba.core.registry import cpu_target

            for func in _declared:
                setattr(sys.modules[func.__module__], func.__name__, njit(cache=True)(func))
            # numba looks for a BLAS (scipy's) when it sets up its compiler: a quarter of a
            # second where scipy is installed, and no loop of ours calls one.
            blocked = not any(name.startswith("scipy.linalg") for name in sys.modules)
            if blocked:
                sys.modules["scipy.linalg.cython_blas"] = None  # importing it fails: "no BLAS"
            try:
                cpu_target.target_context.refresh()  # the set-up, now rather than at a first call
            finally:
                if blocked:
                    sys.modules.pop("scipy.linalg.cython_blas", None)
            _compiled = True
        if warm_up is not None:
            warm_up()

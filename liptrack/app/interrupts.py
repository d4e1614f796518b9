"""Ctrl-C and SIGTERM as the command line takes them: a KeyboardInterrupt where the run can
stop cleanly (the frames done are written, no temporary file is left), never inside native code
that calls back into Python.

numba compiles (or loads from its cache) the chain's loops through llvmlite, which calls back
into Python; an exception a signal handler raises inside such a callback cannot reach the run:
Python prints it as "Exception ignored" with a traceback and carries on. While ``deferred()``
is active a signal only records the request, and the KeyboardInterrupt comes when it ends (a
stop asked for while the loops compile, once after installing, waits up to about 10 s).
Measured: SIGTERM 1.5 s into a first run printed llvmlite's traceback and the run went on to
the end; now every delay stops with one line.
"""

from __future__ import annotations

import contextlib
import signal
import threading

_depth = 0
_pending = False


def stop(signum, frame) -> None:
    """The handler for SIGINT and SIGTERM (install: ``install()``)."""
    global _pending
    if _depth:
        _pending = True
        return
    raise KeyboardInterrupt


def install() -> None:
    """Ctrl-C and SIGTERM (a job killed, a session closed) both stop the run through ``stop``
    (only the main thread can take signals)."""
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, stop)


@contextlib.contextmanager
def deferred():
    """A stop asked for inside the block takes effect at its end."""
    global _depth, _pending
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if not _depth and _pending:
            _pending = False
            raise KeyboardInterrupt

"""One family for the errors a user causes: a footage, option, file or rig that cannot be
used. Each names the file (or option) and the problem in one line; the command line prints
it and exits 1 (2 for a bad argument), the Blender extension reports it. Anything else that
escapes is a bug, and shows as one."""

from __future__ import annotations

import os
import re
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager


class LiptrackError(Exception):
    """Base of every user-facing error (FootageError, OutputError, RigError, ...)."""


class AnalysisError(Exception):
    """The analysis of one frame failed (a snake diverged, hue features out of range): that
    frame is lost with this reason, the tracking goes on. Not a user's error."""


@contextmanager
def native_stderr() -> Iterator[list[str]]:
    """What native code (USD's diagnostics, FFmpeg through OpenCV) writes on the process's
    standard error during the block, kept from the terminal, where it would sit beside
    liptrack's own line: its non-empty lines, filled in when the block ends, for the caller
    to report in its own words. Where standard error is no file (a console that is not one)
    nothing is captured."""
    lines: list[str] = []
    try:
        fd = sys.__stderr__.fileno()
    except (AttributeError, OSError, ValueError):
        yield lines
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), fd)
        try:
            yield lines
        finally:
            os.dup2(saved, fd)
            os.close(saved)
            held.seek(0)
            text = held.read().decode("utf-8", errors="replace")
            lines.extend(line.strip() for line in text.splitlines() if line.strip())


def native_message(line: str) -> str:
    """A native diagnostic without its source location and context: USD's "Warning: in F at
    line N of FILE -- message (instantiating stage on stage @x@ <0x...>)" as "message"."""
    message = line.split(" -- ", 1)[1].strip() if " -- " in line else line
    return re.sub(r"\s*\((?:instantiating|in) [^()]*<0x[0-9a-f]+>\)\s*$", "", message)

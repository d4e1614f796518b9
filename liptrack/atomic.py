"""The user's files: atomic output (write to a temporary file beside the target, then
rename), outputs that may not touch an input, and JSON inputs read with bounds.

A reader never sees a half-written file, and a failed or cancelled write leaves
whatever was there before untouched.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import LiptrackError


class OutputError(LiptrackError):
    """An output that cannot be written; the message names the path."""


def check_writable(path: str | os.PathLike) -> Path:
    """Fail early, before any work, when ``path`` cannot be written."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise OutputError(f"{path}: is a folder, not a file")
    if not parent.is_dir():
        raise OutputError(f"{path}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise OutputError(f"{path}: the folder {parent} is not writable")
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(f"{path}: the file is not writable")
    return path


def check_outputs(outputs, inputs=()) -> None:
    """Refuse, before any work, outputs that are no plain files (a device, a pipe, a link: it
    would be replaced, or written through), that are given twice, or that are an input of the
    run (the footage, a picture of its folder, the rig, the mapping table): writing them
    would destroy what the user made. ``None`` entries are skipped."""
    inputs = [Path(p) for p in inputs if p is not None]
    taken: dict[str, Path] = {}
    for source in inputs:
        members = [source]
        if source.is_dir():
            members += [f for f in source.iterdir() if f.is_file()]
        for member in members:
            if member.exists():
                taken[os.path.realpath(member)] = source
    seen: dict[str, Path] = {}
    for out in (Path(p) for p in outputs if p is not None):
        if out.is_dir() and not out.is_symlink():
            raise OutputError(f"{out}: is a folder, not a file")
        if out.is_symlink() or (out.exists() and not out.is_file()):
            raise OutputError(
                f"{out}: not a regular file (a device, a pipe or a link); outputs must be plain files"
            )
        key = os.path.realpath(out)
        if key in taken:
            where = f" (in {taken[key]})" if taken[key].is_dir() else ""
            raise OutputError(f"{out}: is an input of this run{where}; writing it would destroy it")
        if key in seen:
            raise OutputError(f"{out}: given twice as an output (also as {seen[key]})")
        seen[key] = out


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[str]:
    """Yield a temporary path with the same suffix beside ``path``; rename on success.

    The suffix is kept because some writers (OpenCV's VideoWriter) choose the
    container from it.
    """
    path = check_writable(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".part{path.suffix}", dir=path.parent)
    except OSError as exc:  # a folder that refuses files although its permissions allow them
        raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from exc
    os.close(fd)
    # mkstemp makes the file private; give it the permissions a plain open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        yield tmp
        try:
            os.replace(tmp, path)
        except OSError as exc:
            raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from exc
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename == tmp:
            # Writing the temporary file failed (a full disk): named after the output, not
            # the temporary file the user never asked for.
            raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from exc
        raise


#: A JSON input (a track file, a mapping table) larger than this is refused unread.
MAX_JSON_BYTES = 1 << 30


def read_json(path: str | os.PathLike, what: str, error=ValueError, limit: int = MAX_JSON_BYTES):
    """The JSON document in ``path``: ``error`` (an exception class) naming the file and
    ``what`` it should be, for a file that is missing, not a regular file (a pipe would
    hang, a device never end), too large, unreadable, or nested too deep to parse."""
    path = Path(path)
    try:
        info = path.stat()
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except OSError as exc:
        raise error(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not path.is_file():
        raise error(f"{path}: not a regular file (a folder, a pipe or a device); expected {what}")
    if info.st_size > limit:
        raise error(f"{path}: {info.st_size} bytes is too large for {what}")
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except RecursionError:
        raise error(f"{path}: nested too deep to be {what}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise error(f"{path}: not a readable {what} ({exc})") from None

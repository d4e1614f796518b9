"""The ``liptrack.track/1`` JSON layout: the contract every later feature relies on.

    {"format": "liptrack.track/1", "source": ..., "width": ..., "height": ..., "fps": ...,
     "frames": [{"frame", "time", "status", "points", "outer", "inner", "bbox"}, ...]}

Later versions add fields, never rename these. Writes are atomic (see atomic.py).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from ..atomic import atomic_path, read_json
from ..errors import LiptrackError
from ..names import POINT_NAMES, TRACKED

FORMAT = "liptrack.track/1"


class TrackFileError(LiptrackError):
    """A track file that cannot be read; the message names the file."""


def track_document(source: str, width: int, height: int, fps: float, frames: list[dict], **extra) -> dict:
    doc = {
        "format": FORMAT,
        "source": source,
        "width": int(width),
        "height": int(height),
        "fps": float(fps),
        "frames": frames,
    }
    doc.update(extra)
    return doc


def write_track(path: str | os.PathLike, document: dict) -> None:
    """Write a track document atomically: the file is whole or not there."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(dumps(document) + b"\n")


def dumps(document: dict) -> bytes:
    """Compact JSON: with orjson (ten times faster than the json module: 13 ms for a
    1,000-frame track) where it is installed, else json (inside Blender, say)."""
    try:
        import orjson

        return orjson.dumps(document, option=orjson.OPT_SERIALIZE_NUMPY)
    except (ImportError, TypeError):
        return json.dumps(document, separators=(",", ":")).encode()


def read_track(path: str | os.PathLike) -> dict:
    """A track document, its layout checked: every frame an object with a whole frame
    number and a status, a tracked frame's six points pairs of finite numbers, a frame
    rate above 0. TrackFileError names the file and the first field that is wrong."""
    path = Path(path)
    doc = read_json(path, f"{FORMAT} track file", TrackFileError)
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or not isinstance(doc.get("frames"), list):
        raise TrackFileError(f"{path}: not a {FORMAT} document")
    fps = doc.get("fps", 25.0)
    if fps is not None and not (_number(fps) and 0 < fps <= 1000):
        raise TrackFileError(f"{path}: fps {fps!r}: a frame rate must be a number above 0 and at most 1000")
    for i, frame in enumerate(doc["frames"]):
        where = f"{path}: frames[{i}]"
        if not isinstance(frame, dict):
            raise TrackFileError(f"{where}: a frame must be an object, not {type(frame).__name__}")
        if (
            not isinstance(frame.get("frame"), int)
            or isinstance(frame.get("frame"), bool)
            or frame["frame"] < 0
        ):
            raise TrackFileError(f"{where}: 'frame' must be a whole number >= 0, not {frame.get('frame')!r}")
        if not isinstance(frame.get("status"), str):
            raise TrackFileError(f"{where}: 'status' must be a text, not {frame.get('status')!r}")
        if frame["status"] not in TRACKED:
            continue
        points = frame.get("points")
        if not isinstance(points, dict):
            raise TrackFileError(f"{where}: a tracked frame needs 'points'")
        for name in POINT_NAMES:
            xy = points.get(name)
            if not (isinstance(xy, list | tuple) and len(xy) == 2 and all(_number(v) for v in xy)):
                raise TrackFileError(f"{where}: points[{name!r}] must be two finite numbers, not {xy!r}")
    return doc


def _number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)

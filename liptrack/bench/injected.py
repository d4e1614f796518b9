"""Failures painted on real footage where a reference track puts the lips.

The feedback loop is judged on what it mends: real clips (their own faces, skin and
light) with a known trouble painted in, scored against the clean clip's reference
track. Each kind covers a window of the clip after its first frames, which stay clean so
that the loop can calibrate its speaker model on them (the neutral is sought in the
first CalibrationParams.neutral_search frames):

* ``highlight``: a bright specular spot on the lower lip (wet lips, a lamp);
* ``beard``: a dark, textured, beard-like patch against one lip corner;
* ``teeth_gap``: white teeth with a dark gap between the rows in the open mouth;
* ``lip_occlusion``: a patch of the face's own skin over the upper lip (a finger, a
  fold), a few frames;
* ``hand``: a hand-like occluder (the skin's colour, brighter) crossing the mouth;
* ``lighting``: the light drops and warms suddenly and stays so;
* ``jpeg``: heavy JPEG compression (quality 8).

Colours come from the clean frame itself (its cheek beside the mouth), so a dark face
gets a dark finger and a pale one a pale finger: the test is of the loop, not of a
colour that no face has.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..model.calibration import CalibrationParams
from .synthetic import _blob, paint_highlight, paint_teeth_gap

KINDS = ("highlight", "beard", "teeth_gap", "lip_occlusion", "hand", "lighting", "jpeg")
#: The kinds that hide the lips: the loop should call their points occluded.
OCCLUDING = ("lip_occlusion", "hand")
JPEG_QUALITY = 8


def window(kind: str, frames: int) -> tuple[int, int]:
    """The frames [first, last) that ``kind`` is painted on, in a clip of ``frames``."""
    start = min(CalibrationParams().neutral_search, frames // 3)
    rest = frames - start
    if kind == "highlight":
        return start, start + rest // 2
    if kind == "lip_occlusion":
        first = start + rest // 3
        return first, first + max(6, rest // 8)
    if kind == "hand":
        first = start + rest // 2
        return first, min(frames, first + max(12, rest // 5))
    if kind == "lighting":
        return start + rest // 3, frames
    return start, frames  # beard, teeth_gap, jpeg: the rest of the clip


def _points(frame: dict) -> dict[str, np.ndarray]:
    return {k: np.asarray(v, float) for k, v in frame["points"].items()}


def skin_colour(image: np.ndarray, frame: dict) -> np.ndarray:
    """The face's skin beside the mouth (BGR): the median of both cheeks' patches."""
    p = _points(frame)
    width = float(np.linalg.norm(p["corner_right"] - p["corner_left"]))
    h, w = image.shape[:2]
    r = max(2, int(0.12 * width))
    patches = []
    for corner, side in ((p["corner_left"], -1), (p["corner_right"], 1)):
        x, y = int(corner[0] + side * 0.45 * width), int(corner[1] - 0.1 * width)
        patch = image[max(0, y - r) : min(h, y + r), max(0, x - r) : min(w, x + r)]
        if patch.size:
            patches.append(patch.reshape(-1, 3))
    if not patches:
        return np.array([120.0, 150.0, 200.0])
    return np.median(np.concatenate(patches), axis=0).astype(float)


def paint(image: np.ndarray, frame: dict, kind: str, index: int, frames: int, seed: int = 0) -> np.ndarray:
    """``image`` (frame ``index`` of ``frames``) with ``kind`` painted where the reference
    ``frame`` (a track-file entry with six points) puts the lips; unchanged outside the
    kind's window or where the reference has no mouth."""
    if kind not in KINDS:
        raise ValueError(f"unknown failure {kind!r} (known: {', '.join(KINDS)})")
    first, last = window(kind, frames)
    if not first <= index < last:
        return image
    if kind == "jpeg":
        ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        return cv2.imdecode(data, cv2.IMREAD_COLOR) if ok else image
    if kind == "lighting":
        # Dimmer and warmer: a lamp switched off, daylight left from one side.
        gain = np.array([0.45, 0.55, 0.7], np.float32)
        return np.clip(image.astype(np.float32) * gain + 0.5, 0, 255).astype(np.uint8)
    if not frame.get("points"):
        return image
    p = _points(frame)
    width = float(np.linalg.norm(p["corner_right"] - p["corner_left"]))
    mid_x = 0.5 * (p["corner_left"][0] + p["corner_right"][0])
    if kind == "highlight":
        return paint_highlight(image, p)
    skin = skin_colour(image, frame)
    if kind == "beard":
        # Stubble: dark hair over the skin, with grain.
        corner = p["corner_right"]
        out = _blob(
            image,
            (corner[0] + 0.06 * width, corner[1] + 0.02 * width),
            (0.12 * width, 0.1 * width),
            0.3 * skin,
        )
        rng = np.random.default_rng(seed + index)
        grain = rng.normal(0.0, 12.0, out.shape[:2]).astype(np.float32)[..., None]
        mask = np.abs(out.astype(np.int16) - image.astype(np.int16)).max(axis=2, keepdims=True) > 8
        return np.clip(out + grain * mask, 0, 255).astype(np.uint8)
    if kind == "teeth_gap":
        return paint_teeth_gap(image, p)
    if kind == "lip_occlusion":
        # The whole upper lip's middle, edges and all (a finger laid across it).
        upper = p["outer_upper"][1], p["inner_upper"][1]
        thick = max(2.0, upper[1] - upper[0])
        centre = (mid_x - 0.05 * width, 0.5 * (upper[0] + upper[1]))
        return _blob(image, centre, (0.3 * width, 0.5 * thick + 0.06 * width), skin, softness=0.15)
    # hand: an upright, finger-like occluder sweeping across the mouth from left to right.
    t = (index - first) / max(1, last - first - 1)
    x = p["corner_left"][0] - 0.5 * width + t * 2.0 * width
    y = 0.5 * (p["outer_upper"][1] + p["outer_lower"][1])
    colour = np.clip(skin * 1.12 + 8, 0, 255)
    return _blob(image, (x, y), (0.22 * width, 0.75 * width), colour, softness=0.2, angle=8.0)

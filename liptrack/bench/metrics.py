"""Accuracy measures: control-point error in percent of the mouth width.

Ground truth comes as iBUG 300-W ``.pts`` files (68 points, 1-based) or as
``liptrack.track/1`` documents (the reference landmarker's output, the synthetic
bench's truth). Both are turned into the six named points of the tracker.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..names import POINT_NAMES, TRACKED

#: The six tracker points in the iBUG 68-point layout (0-based).
IBUG68_INDEX = {
    "corner_left": 48,
    "corner_right": 54,
    "outer_upper": 51,
    "outer_lower": 57,
    "inner_upper": 62,
    "inner_lower": 66,
}


def read_pts(path: str | os.PathLike) -> np.ndarray:
    """An iBUG ``.pts`` file as a (N, 2) float array of 0-based pixel positions."""
    lines = Path(path).read_text().split("\n")
    start = next(i for i, line in enumerate(lines) if line.strip() == "{") + 1
    end = next(i for i, line in enumerate(lines) if line.strip() == "}")
    return np.array([[float(v) for v in line.split()] for line in lines[start:end]]) - 1.0


def points_from_ibug68(landmarks: np.ndarray) -> dict[str, np.ndarray]:
    return {name: np.asarray(landmarks[i], float) for name, i in IBUG68_INDEX.items()}


def mouth_width(points: dict) -> float:
    return float(np.linalg.norm(np.subtract(points["corner_right"], points["corner_left"])))


def point_errors(points: dict, truth: dict) -> dict[str, float]:
    """Distance of each tracked point to the truth, in percent of the true mouth width."""
    width = mouth_width(truth)
    return {
        name: 100.0 * float(np.linalg.norm(np.subtract(points[name], truth[name]))) / width
        for name in POINT_NAMES
        if name in truth and name in points
    }


def compare_tracks(track: dict, reference: dict) -> dict:
    """Per-frame errors of a track against a reference document (same frame numbers).

    Returns ``{"errors": (F, 6) array in % of mouth width (NaN where either side is
    lost), "frames": frame numbers, "lost": frames the track lost but the reference has}``.
    """
    ref = {f["frame"]: f for f in reference["frames"] if f.get("status") in TRACKED}
    rows, frames, lost = [], [], []
    for f in track["frames"]:
        r = ref.get(f["frame"])
        if r is None:
            continue
        frames.append(f["frame"])
        if f.get("status") not in TRACKED:
            lost.append(f["frame"])
            rows.append([np.nan] * len(POINT_NAMES))
            continue
        e = point_errors(f["points"], r["points"])
        rows.append([e[n] for n in POINT_NAMES])
    return {"errors": np.array(rows, float).reshape(-1, len(POINT_NAMES)), "frames": frames, "lost": lost}

"""Accuracy measures: control-point error in percent of the mouth width.

Ground truth comes as iBUG 300-W ``.pts`` files (68 points, 1-based) or as
``liptrack.track/1`` documents (the reference landmarker's output, the synthetic
bench's truth). Both are turned into the six named points of the tracker.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..analysis.corners import mouth_axes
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


#: A mouth whose inner lips lie closer than this (a share of its width) is closed, for the
#: offsets' split (a closed and an open mouth are off in different ways).
CLOSED_OPENING = 0.05


def signed_offsets(points: dict, truth: dict) -> dict[str, tuple[float, float]]:
    """Where each tracked point lies from the truth, in percent of the true mouth width, along
    the true corners' line and across it (+ down, toward the chin). Along, a corner's offset is
    + outward (the mouth found wider) and a middle point's + toward the right corner: a bias
    shared by many faces reads as a sign, where point_errors gives only distances."""
    width, along, across = mouth_axes(truth)
    out = {}
    for name in POINT_NAMES:
        if name in truth and name in points:
            d = np.subtract(points[name], truth[name]) / width * 100.0
            a = float(d @ along)
            out[name] = (-a if name == "corner_left" else a, float(d @ across))
    return out


def is_closed(truth: dict) -> bool:
    """Whether the true mouth is closed: its inner lips within CLOSED_OPENING of its width."""
    return _shut(opening(truth, truth))


def _shut(openings):
    """Whether inner openings (opening: % of the true mouth width) are a closed mouth's."""
    return openings < 100.0 * CLOSED_OPENING


#: Tracked this much more open than the truth (% of its mouth width), a closed mouth is shown
#: open: the animated lips part where the speaker's are shut.
SHOWN_OPEN = 10.0
#: An open mouth (its inner lips at least OPEN_OPENING apart) tracked with its inner lips
#: within CLOSED_OPENING is shown closed: a spoken vowel missing from the animation.
OPEN_OPENING = 15.0


def opening(points: dict, truth: dict) -> float:
    """How far apart the inner lips of ``points`` are, across the true mouth (its corners'
    line), in percent of the true mouth width: what parts the animated lips."""
    width, _, across = mouth_axes(truth)
    return 100.0 * float(np.subtract(points["inner_lower"], points["inner_upper"]) @ across) / width


def mouth_state_misses(openings: np.ndarray) -> dict:
    """Of items' (tracked, true) inner openings ((N, 2), % of the true mouth width; rows with
    NaN left out): how many true mouths were closed and the share of them shown open (tracked
    SHOWN_OPEN wider than they are), and how many were open (OPEN_OPENING or more) and the share
    of them shown closed (tracked within CLOSED_OPENING)."""
    o = np.asarray(openings, float).reshape(-1, 2)
    o = o[np.isfinite(o).all(axis=1)]
    tracked, true = o[:, 0], o[:, 1]
    closed = _shut(true)
    wide = true >= OPEN_OPENING
    return {
        "closed": int(closed.sum()),
        "shown_open": float(np.mean(tracked[closed] - true[closed] > SHOWN_OPEN)) if closed.any() else 0.0,
        "open": int(wide.sum()),
        "shown_closed": float(np.mean(_shut(tracked[wide]))) if wide.any() else 0.0,
    }


def compare_tracks(track: dict, reference: dict) -> dict:
    """Per-frame errors of a track against a reference document (same frame numbers).

    Returns ``{"errors": (F, 6) array in % of mouth width (NaN where either side is
    lost), "offsets": (F, 6, 2) the signed_offsets (NaN where lost), "closed": (F,) whether
    the reference's mouth is closed, "openings": (F, 2) the tracked and the reference's
    inner openings (opening; the tracked NaN where lost), "frames": frame numbers, "lost":
    frames the track lost but the reference has}``.
    """
    ref = {f["frame"]: f for f in reference["frames"] if f.get("status") in TRACKED}
    rows, offsets, closed, openings, frames, lost = [], [], [], [], [], []
    for f in track["frames"]:
        r = ref.get(f["frame"])
        if r is None:
            continue
        frames.append(f["frame"])
        true_opening = opening(r["points"], r["points"])
        closed.append(bool(_shut(true_opening)))  # is_closed, from the opening measured once
        if f.get("status") not in TRACKED:
            openings.append((np.nan, true_opening))
            lost.append(f["frame"])
            rows.append([np.nan] * len(POINT_NAMES))
            offsets.append([(np.nan, np.nan)] * len(POINT_NAMES))
            continue
        e = point_errors(f["points"], r["points"])
        o = signed_offsets(f["points"], r["points"])
        rows.append([e[n] for n in POINT_NAMES])
        offsets.append([o[n] for n in POINT_NAMES])
        openings.append((opening(f["points"], r["points"]), true_opening))
    n = len(POINT_NAMES)
    return {
        "errors": np.array(rows, float).reshape(-1, n),
        "offsets": np.array(offsets, float).reshape(-1, n, 2),
        "closed": np.array(closed, bool),
        "openings": np.array(openings, float).reshape(-1, 2),
        "frames": frames,
        "lost": lost,
    }

"""Lucas-Kanade tracking of a few outer-lip points from frame to frame.

The mouth is closed on the first frames, so the lip map there is one region; the
tracked points then keep the two lips together when they separate into two
regions (an open [a]), and predict where to look in the next frame.
"""

from __future__ import annotations

import cv2
import numpy as np

_LK = dict(
    winSize=(15, 15),
    maxLevel=2,
    criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03),
)


def track_points(
    previous_grey: np.ndarray, grey: np.ndarray, points: np.ndarray, max_error: float = 20.0
) -> tuple[np.ndarray, np.ndarray]:
    """Follow ``points`` (N, 2, frame pixels) from one grey frame to the next.

    Returns the new positions (N, 2) and a boolean (N,) of the points tracked in
    both directions (forward-backward check within 1 pixel).
    """
    if len(points) == 0:
        return np.zeros((0, 2), np.float32), np.zeros(0, bool)
    p0 = points.astype(np.float32).reshape(-1, 1, 2)
    p1, st1, err = cv2.calcOpticalFlowPyrLK(previous_grey, grey, p0, None, **_LK)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(grey, previous_grey, p1, None, **_LK)
    fb = np.linalg.norm((back - p0).reshape(-1, 2), axis=1)
    ok = (st1.ravel() == 1) & (st2.ravel() == 1) & (fb < 1.0) & (err.ravel() < max_error)
    return p1.reshape(-1, 2), ok


def rigid_shift(old: np.ndarray, new: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Median displacement (2,) of the points tracked well; zero when none was."""
    if not ok.any():
        return np.zeros(2, np.float32)
    return np.median(new[ok] - old[ok], axis=0).astype(np.float32)

"""Lucas-Kanade tracking of a few outer-lip points from frame to frame.

The mouth is closed on the first frames, so the lip map there is one region; the
tracked points then keep the two lips together when they separate into two
regions (an open [a]), and predict where to look in the next frame.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .small import median

_LK = dict(
    winSize=(15, 15),
    maxLevel=2,
    criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03),
)
#: The lips' contour points: an 11-pixel window costs half a 15-pixel one and, measured
#: on the dev clips, the synthetic bench (lamp switch included) follows them as well. The
#: head's features keep the larger window: with 11 pixels a lamp switched on mid-clip
#: throws the head pose off (FAP errors x 10 on the synthetic lamp_switch clip). Two
#: pyramid levels are enough for the lips' motion between frames (the GRID clips and the
#: synthetic bench track identically with three; tpsmm median 8.15 -> 8.09 %; one level
#: loses on tpsmm, mean 9.3 -> 9.6 %).
_LIPS_LK = dict(_LK, winSize=(11, 11), maxLevel=1)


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
    p1, st1, err = cv2.calcOpticalFlowPyrLK(previous_grey, grey, p0, None, **_LIPS_LK)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(grey, previous_grey, p1, None, **_LIPS_LK)
    fb2 = np.square(back - p0).sum(axis=2).ravel()  # squared forward-backward distance
    ok = (st1.ravel() == 1) & (st2.ravel() == 1) & (fb2 < 1.0) & (err.ravel() < max_error)
    return p1.reshape(-1, 2), ok


def rigid_shift(old: np.ndarray, new: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Median displacement (2,) of the points tracked well; zero when none was."""
    if not ok.any():
        return np.zeros(2, np.float32)
    return median(new[ok] - old[ok]).astype(np.float32)


class HeadTracker:
    """The head's own motion: Lucas-Kanade on corners of the upper face (eyes, nose), which
    the jaw and the lips do not move, fitted frame to frame with a similarity (translation,
    scale, roll) that is robust to a few bad points (RANSAC)."""

    #: The part of the face box searched for features: above the mouth.
    REGION = (0.15, 0.15, 0.85, 0.62)  # x0, y0, x1, y1 as fractions of the face box

    #: (At half resolution the head tracker costs half as much, but its head pose moves
    #: the feedback loop's camera less exactly: on the tpsmm clip the loop went from
    #: 14.2 -> 12.2 % to 14.2 -> 16.6 %. It stays at full resolution.)

    def __init__(self):
        self.points: np.ndarray | None = None
        self.window: tuple[int, int, int, int] | None = None
        self.grey: np.ndarray | None = None

    def _grey(self, bgr: np.ndarray) -> np.ndarray:
        x0, y0, x1, y1 = self.window
        return cv2.cvtColor(bgr[y0:y1, x0:x1], cv2.COLOR_BGR2GRAY)

    def seed(self, bgr: np.ndarray, face: tuple[float, float, float, float]) -> bool:
        """Pick features inside ``face`` (x, y, w, h); False when too few are found."""
        h, w = bgr.shape[:2]
        fx, fy, fw, fh = face
        m = 0.3
        x0, y0 = max(0, int(fx - m * fw)), max(0, int(fy - m * fh))
        x1, y1 = min(w, int(fx + (1 + m) * fw)), min(h, int(fy + (1 + m) * fh))
        if x1 - x0 < 16 or y1 - y0 < 16:
            self.points = None
            return False
        rx0, ry0, rx1, ry1 = self.REGION
        ax0, ay0 = max(x0, int(fx + rx0 * fw)), max(y0, int(fy + ry0 * fh))
        ax1, ay1 = min(x1, max(ax0, int(fx + rx1 * fw))), min(y1, max(ay0, int(fy + ry1 * fh)))
        # Corners are looked for in that part only, but the crop keeps a few pixels around it:
        # the corner measure there reads its 3 x 3 derivatives, as it would in the whole face.
        cx0, cy0 = max(x0, ax0 - 4), max(y0, ay0 - 4)
        grey = cv2.cvtColor(bgr[cy0 : min(y1, ay1 + 4), cx0 : min(x1, ax1 + 4)], cv2.COLOR_BGR2GRAY)
        mask = np.zeros_like(grey)
        mask[ay0 - cy0 : ay1 - cy0, ax0 - cx0 : ax1 - cx0] = 255
        found = cv2.goodFeaturesToTrack(
            grey, maxCorners=24, qualityLevel=0.01, minDistance=max(3, int(fw / 16)), mask=mask
        )
        if found is None or len(found) < 6:
            self.points = None
            return False
        points = found.reshape(-1, 2) + np.array([cx0, cy0], np.float32)
        # Work in a window around the features with room for the head to move (a third of
        # the face): the whole face would make every pyramid dearer for nothing.
        pad = 0.35 * fw
        lo, hi = points.min(axis=0) - pad, points.max(axis=0) + pad
        x0, y0 = max(0, int(lo[0])), max(0, int(lo[1]))
        x1, y1 = min(w, int(hi[0]) + 1), min(h, int(hi[1]) + 1)
        self.window = (x0, y0, x1, y1)
        self.grey = self._grey(bgr)
        self.points = points
        return True

    #: The most a head scales or rolls between two frames. Measured, real head motion stays
    #: below (scale at most 0.5 % and 2.7 % a frame on the synthetic head-motion render and the
    #: tpsmm clip; roll up to 0.076 rad, 4.4 degrees, in tpsmm's jolts); a larger step is the
    #: features failing, as under a lamp switched on mid-shot, which breaks Lucas-Kanade's
    #: constant brightness (the synthetic lamp switch: scale 1.05 in one frame).
    MAX_SCALE_STEP = 0.04
    #: (At 0.06 rad tpsmm's jolts were taken for failures: each lost its frame's motion, the
    #: head pose drifted, and the mouth in the neutral's frame moved 42 % of its width at the
    #: 90th percentile against 22 % now.)
    MAX_ROLL_STEP = 0.1  # radians
    #: Fewer features than this left (RANSAC drops some on every frame): pick new ones on
    #: this frame, its motion measured, rather than lose the next frame's.
    MIN_FEATURES = 6

    @classmethod
    def _plausible(cls, matrix: np.ndarray) -> bool:
        (a, _, _), (b, _, _) = matrix.tolist()  # [[a, -b, tx], [b, a, ty]]
        scale, roll = math.hypot(a, b), math.atan2(b, a)
        return abs(scale - 1.0) <= cls.MAX_SCALE_STEP and abs(roll) <= cls.MAX_ROLL_STEP

    def update(self, bgr: np.ndarray) -> np.ndarray | None:
        """The 2x3 similarity from the last frame to this one (frame pixels), or None when
        the features are lost (seed again)."""
        if self.points is None:
            return None
        x0, y0, _, _ = self.window
        grey = self._grey(bgr)
        offset = np.array([x0, y0], np.float32)
        # Forward only: RANSAC below throws out the points a backward check would.
        p1, status, _ = cv2.calcOpticalFlowPyrLK(
            self.grey, grey, (self.points - offset).reshape(-1, 1, 2), None, **_LK
        )
        new = p1.reshape(-1, 2) + offset
        ok = status.ravel() == 1
        if ok.sum() < 5:
            self.points = None
            return None
        cv2.setRNGSeed(0)  # RANSAC draws at random: the same input must give the same head
        matrix, inliers = cv2.estimateAffinePartial2D(
            self.points[ok], new[ok], method=cv2.RANSAC, ransacReprojThreshold=1.0
        )
        if matrix is None or not self._plausible(matrix):
            self.points = None
            return None
        keep = ok.copy()
        keep[np.flatnonzero(ok)] = inliers.ravel().astype(bool)
        self.points, self.grey = new[keep], grey
        return matrix

    def running_out(self) -> bool:
        """Too few features are left to follow the next frame (see MIN_FEATURES)."""
        return self.points is None or len(self.points) < self.MIN_FEATURES

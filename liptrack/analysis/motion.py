"""Lucas-Kanade tracking of a few outer-lip points from frame to frame.

The mouth is closed on the first frames, so the lip map there is one region; the
tracked points then keep the two lips together when they separate into two
regions (an open [a]), and predict where to look in the next frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .resample import halve, halvings_below
from .small import median


@dataclass(frozen=True)
class MotionParams:
    """Lucas-Kanade for the lips and the head, and the head tracker's checks (TUNING.md)."""

    #: The head's features: a 15-pixel window over three pyramid levels (a lamp switched on
    #: throws a smaller one off) ...
    head_window: int = 15
    head_levels: int = 2
    #: ... the lips' contour points: an 11-pixel window costs half a 15-pixel one and follows
    #: them as well, and two pyramid levels suffice for the lips' motion between frames.
    lips_window: int = 11
    lips_levels: int = 1
    #: Lucas-Kanade's iterations and the step (pixels) it stops under, OpenCV's usual ones.
    iterations: int = 20
    epsilon: float = 0.03
    #: Lucas-Kanade's cost grows with the pixels of its window, which grow with the square of
    #: the face's size in the footage, while what it must resolve is a fraction of the face.
    #: So the grey windows are halved (2 x 2 means) until the face would be narrower than
    #: this many pixels of YuNet's face box (115 of it are the 150 pixels of the Haar
    #: cascade's box the head and lip trackers were tuned with): the dev clips' faces
    #: (106-198 pixels) are tracked at full size, HD footage at 115-230 pixels of face. (At
    #: half resolution everywhere the head pose moves the loop's camera less exactly.)
    tracking_face_width: int = 115
    #: The part of the face box searched for the head's features, above the mouth (x0, y0,
    #: x1, y1 as fractions of the box), and how many corners are picked there at most.
    head_region: tuple[float, float, float, float] = (0.15, 0.15, 0.85, 0.62)
    head_features: int = 24
    #: The most a head scales or rolls (radians) between two frames. Measured, real head
    #: motion stays below (scale at most 0.5 % and 2.7 % a frame on the synthetic head-motion
    #: render and the tpsmm clip; roll up to 0.076 rad in tpsmm's jolts); a larger step is the
    #: features failing, as under a lamp switched on mid-shot (the synthetic lamp switch:
    #: scale 1.05 in one frame). At 0.06 rad tpsmm's jolts were taken for failures.
    max_scale_step: float = 0.04
    max_roll_step: float = 0.1
    #: Fewer features than this left (RANSAC drops some on every frame): pick new ones on
    #: this frame, its motion measured, rather than lose the next frame's.
    min_features: int = 6

    def lk(self, window: int, levels: int) -> dict:
        """calcOpticalFlowPyrLK's settings for a window and pyramid levels."""
        criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, self.iterations, self.epsilon)
        return dict(winSize=(window, window), maxLevel=levels, criteria=criteria)


MOTION = MotionParams()


def halvings(face_width: float, params: MotionParams = MOTION) -> int:
    """How many times a grey window is halved for a face ``face_width`` pixels wide."""
    return halvings_below(params.tracking_face_width / face_width) if face_width > 0 else 0


class GreyWindow:
    """A window of the frame in grey, halved ``halvings`` times, and the maps between its
    pixels and the frame's (a halved pixel covers 2 x 2 of the finer ones)."""

    def __init__(self, bgr: np.ndarray, window: tuple[int, int, int, int], halvings: int = 0):
        x0, y0, x1, y1 = window
        # The window is what the halvings cover (see resample.halve): sides a multiple of 2^halvings.
        unit = 1 << halvings
        x1, y1 = x1 - (x1 - x0) % unit, y1 - (y1 - y0) % unit
        self.window, self.halvings = (x0, y0, x1, y1), halvings
        self.grey = halve(cv2.cvtColor(bgr[y0:y1, x0:x1], cv2.COLOR_BGR2GRAY), halvings)
        self.scale = 0.5**halvings
        self._origin = np.array([x0, y0], np.float32)

    def of_frame(self, points: np.ndarray) -> np.ndarray:
        """Frame pixels -> this window's."""
        if self.halvings == 0:
            return points - self._origin
        return (points - self._origin + 0.5) * self.scale - 0.5

    def to_frame(self, points: np.ndarray) -> np.ndarray:
        """This window's pixels -> the frame's."""
        if self.halvings == 0:
            return points + self._origin
        return (points + 0.5) / self.scale - 0.5 + self._origin

    def same_frame(self, bgr: np.ndarray) -> GreyWindow:
        """The same window of another frame."""
        return GreyWindow(bgr, self.window, self.halvings)


def track_points(
    previous: GreyWindow,
    current: GreyWindow,
    points: np.ndarray,
    max_error: float = 20.0,
    params: MotionParams = MOTION,
) -> tuple[np.ndarray, np.ndarray]:
    """Follow ``points`` (N, 2, frame pixels) from one grey window to the same window of the
    next frame.

    Returns the new positions (N, 2, frame pixels) and a boolean (N,) of the points tracked
    in both directions (forward-backward check within 1 pixel of the window).
    """
    if len(points) == 0:
        return np.zeros((0, 2), np.float32), np.zeros(0, bool)
    lk = params.lk(params.lips_window, params.lips_levels)
    p0 = previous.of_frame(points).astype(np.float32).reshape(-1, 1, 2)
    p1, st1, err = cv2.calcOpticalFlowPyrLK(previous.grey, current.grey, p0, None, **lk)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(current.grey, previous.grey, p1, None, **lk)
    fb2 = np.square(back - p0).sum(axis=2).ravel()  # squared forward-backward distance
    ok = (st1.ravel() == 1) & (st2.ravel() == 1) & (fb2 < 1.0) & (err.ravel() < max_error)
    return current.to_frame(p1.reshape(-1, 2)), ok


def rigid_shift(old: np.ndarray, new: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Median displacement (2,) of the points tracked well; zero when none was."""
    if not ok.any():
        return np.zeros(2, np.float32)
    return median(new[ok] - old[ok]).astype(np.float32)


class HeadTracker:
    """The head's own motion: Lucas-Kanade on corners of the upper face (eyes, nose), which
    the jaw and the lips do not move, fitted frame to frame with a similarity (translation,
    scale, roll) that is robust to a few bad points (RANSAC)."""

    def __init__(self, params: MotionParams = MOTION):
        self.params = params
        self._lk = params.lk(params.head_window, params.head_levels)
        self.points: np.ndarray | None = None
        self.grey: GreyWindow | None = None  # the window the features are followed in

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
        k = halvings(fw, self.params)
        rx0, ry0, rx1, ry1 = self.params.head_region
        ax0, ay0 = max(x0, int(fx + rx0 * fw)), max(y0, int(fy + ry0 * fh))
        ax1, ay1 = min(x1, max(ax0, int(fx + rx1 * fw))), min(y1, max(ay0, int(fy + ry1 * fh)))
        # Corners are looked for in that part only, but the crop keeps a few pixels around it:
        # the corner measure there reads its 3 x 3 derivatives, as it would in the whole face.
        margin = 4 << k
        cx0, cy0 = max(x0, ax0 - margin), max(y0, ay0 - margin)
        crop = GreyWindow(bgr, (cx0, cy0, min(x1, ax1 + margin), min(y1, ay1 + margin)), k)
        mask = np.zeros_like(crop.grey)
        mask[(ay0 - cy0) >> k : (ay1 - cy0) >> k, (ax0 - cx0) >> k : (ax1 - cx0) >> k] = 255
        found = cv2.goodFeaturesToTrack(
            crop.grey,
            maxCorners=self.params.head_features,
            qualityLevel=0.01,
            minDistance=max(3, int(fw * crop.scale / 16)),
            mask=mask,
        )
        if found is None or len(found) < self.params.min_features:
            self.points = None
            return False
        points = crop.to_frame(found.reshape(-1, 2))
        # Work in a window around the features with room for the head to move (a third of
        # the face): the whole face would make every pyramid dearer for nothing.
        pad = 0.35 * fw
        lo, hi = points.min(axis=0) - pad, points.max(axis=0) + pad
        x0, y0 = max(0, int(lo[0])), max(0, int(lo[1]))
        x1, y1 = min(w, int(hi[0]) + 1), min(h, int(hi[1]) + 1)
        self.grey = GreyWindow(bgr, (x0, y0, x1, y1), k)
        self.points = points
        return True

    def _plausible(self, matrix: np.ndarray) -> bool:
        (a, _, _), (b, _, _) = matrix.tolist()  # [[a, -b, tx], [b, a, ty]]
        scale, roll = math.hypot(a, b), math.atan2(b, a)
        return abs(scale - 1.0) <= self.params.max_scale_step and abs(roll) <= self.params.max_roll_step

    def update(self, bgr: np.ndarray) -> np.ndarray | None:
        """The 2x3 similarity from the last frame to this one (frame pixels), or None when
        the features are lost (seed again)."""
        if self.points is None:
            return None
        grey = self.grey.same_frame(bgr)
        # Forward only: RANSAC below throws out the points a backward check would.
        p1, status, _ = cv2.calcOpticalFlowPyrLK(
            self.grey.grey, grey.grey, self.grey.of_frame(self.points).reshape(-1, 1, 2), None, **self._lk
        )
        new = grey.to_frame(p1.reshape(-1, 2))
        ok = status.ravel() == 1
        if ok.sum() < 5:
            self.points = None
            return None
        cv2.setRNGSeed(0)  # RANSAC draws at random: the same input must give the same head
        # One pixel of the window Lucas-Kanade worked in.
        matrix, inliers = cv2.estimateAffinePartial2D(
            self.points[ok], new[ok], method=cv2.RANSAC, ransacReprojThreshold=1.0 / grey.scale
        )
        if matrix is None or not self._plausible(matrix):
            self.points = None
            return None
        keep = ok.copy()
        keep[np.flatnonzero(ok)] = inliers.ravel().astype(bool)
        self.points, self.grey = new[keep], grey
        return matrix

    def running_out(self) -> bool:
        """Too few features are left to follow the next frame (see MotionParams.min_features)."""
        return self.points is None or len(self.points) < self.params.min_features

"""Neutral calibration: the closed mouth of the first frames, and the head's pose.

The paper asks the speaker to start with the mouth closed "in order to make a good
initialisation of his mouth proportions": the neutral control points, the mouth
width MW0 (between the corners) and the mouth-nose separation MNS0 come from
those frames. The tracker has no nose point, so MNS0 is estimated from MW0 with
an anthropometric ratio (CalibrationParams.mns_per_mw), and the method is recorded.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..analysis.tracker import FrameResult
from ..errors import LiptrackError
from ..names import POINT_NAMES


@dataclass(frozen=True)
class CalibrationParams:
    """How the neutral is found and measured; the loop's speaker model and the FAPs read the
    same (AnimationParams.calibration), so both start from one neutral."""

    #: MNS0 / MW0. MNS is the distance from the nose base (9.15) to the middle of the upper
    #: lip (2.2), about subnasale-stomion (about 21 mm in adults, Farkas' anthropometric
    #: means); MW is cheilion-cheilion (about 52 mm): 21 / 52 = 0.40.
    mns_per_mw: float = 0.40
    #: At most this many frames are averaged for the neutral.
    neutral_frames: int = 10
    #: A closed run shorter than this is one misread frame or a passing closure, not the rest
    #: the paper asks the speaker to start in (measured: TUNING.md).
    min_neutral_run: int = 3
    #: The neutral is looked for in the first this many tracked frames (two seconds at 25 fps):
    #: the feedback loop holds frames back while it waits for it.
    neutral_search: int = 50
    #: A mouth counts as closed while its inner gap is under this fraction of its width.
    closed_gap: float = 0.08
    #: Largest head roll removed (radians): beyond it the corner line is a smile, not a tilt.
    max_roll: float = 0.35

    @property
    def mns_method(self) -> str:
        ratio = f"{self.mns_per_mw:.2f}"
        return f"estimated: MNS0 = {ratio} x MW0 (anthropometric ratio; the tracker has no nose point)"


DEFAULT = CalibrationParams()


class CalibrationError(LiptrackError):
    """No neutral can be measured (no tracked frame in the range)."""


@dataclass
class Calibration:
    """The neutral face: control points (frame pixels), FAPU distances and the head's rest pose."""

    points: dict[str, tuple[float, float]]
    mw0: float  # pixels
    mns0: float  # pixels
    frames: tuple[int, int]  # first and last frame used (inclusive)
    closed: bool  # every frame used had the mouth closed
    face: tuple[float, float, float, float] | None = None  # face centre x, y, width, roll (NaN: unknown)
    roll0: float = 0.0  # corner line angle, radians
    #: The rules it was found with (head_poses limits the roll by them).
    params: CalibrationParams = DEFAULT
    notes: list[str] = field(default_factory=list)

    @property
    def mns_method(self) -> str:
        """How MNS0 was had (its rules' estimate: the tracker has no nose point)."""
        return self.params.mns_method

    def to_json(self) -> dict:
        return {
            "frames": list(self.frames),
            "closed_mouth": self.closed,
            "points": {n: [round(float(x), 3), round(float(y), 3)] for n, (x, y) in self.points.items()},
            "MW0": round(self.mw0, 3),
            "MNS0": round(self.mns0, 3),
            "fapu": {"MW": round(self.mw0 / 1024, 6), "MNS": round(self.mns0 / 1024, 6)},
            "mns_method": self.mns_method,
            "face": None if self.face is None else [round(v, 3) for v in self.face],
            "roll0": round(self.roll0, 6),
        }


def _gap(frame: FrameResult) -> float:
    p = frame.points
    width = np.hypot(*np.subtract(p["corner_right"], p["corner_left"]))
    return (p["inner_lower"][1] - p["inner_upper"][1]) / max(width, 1e-6)


def closed(frame: FrameResult, params: CalibrationParams = DEFAULT) -> bool:
    """The mouth of a tracked frame is closed (its inner gap under ``params.closed_gap``)."""
    return _gap(frame) <= params.closed_gap


def _roll(points: dict) -> float:
    (x0, y0), (x1, y1) = points["corner_left"], points["corner_right"]
    return float(np.arctan2(y1 - y0, x1 - x0))


def _face_centre(frame: FrameResult) -> tuple[float, float, float, float | None] | None:
    """Face centre x, y, width and roll (None when unknown) of a tracked frame: from the
    tracker's head estimate (the face box as the head moved it) or its face box."""
    head = frame.face_geometry
    if head:
        cx, cy, w, _, roll = head
        return (float(cx), float(cy), float(w), float(roll))
    face = frame.face
    if not face:
        return None
    x, y, w, h = face
    return (x + w / 2.0, y + h / 2.0, float(w), None)


def _closed_runs(tracked: list[FrameResult], params: CalibrationParams) -> list[list[FrameResult]]:
    """The runs of consecutive closed-mouth frames among ``tracked`` (lost frames between
    two closed ones do not break a run: they tell nothing about the mouth)."""
    runs: list[list[FrameResult]] = []
    previous = False
    for f in tracked:
        shut = closed(f, params)
        if shut:
            if not previous:
                runs.append([])
            runs[-1].append(f)
        previous = shut
    return runs


def neutral_frames(frames: list[FrameResult], params: CalibrationParams = DEFAULT) -> list[FrameResult]:
    """The neutral: the first run of at least ``min_neutral_run`` tracked frames with the
    mouth closed (at most its first ``neutral_frames``), among the first ``neutral_search``
    tracked frames.

    When no run is that long there, the longest (the first of equal ones); when the
    footage starts open and never closes there (against the paper's advice), the first
    tracked frames.
    """
    limit = params.neutral_frames
    tracked = [f for f in frames if f.tracked][: params.neutral_search]
    runs = _closed_runs(tracked, params)
    long_enough = [r for r in runs if len(r) >= params.min_neutral_run]
    if long_enough:
        return long_enough[0][:limit]
    if runs:
        return max(runs, key=len)[:limit]
    return tracked[:limit]


def neutral_settled(frames: list[FrameResult], params: CalibrationParams = DEFAULT) -> bool:
    """The frames seen so far (in order) already fix the neutral (see neutral_frames):
    a run of ``neutral_frames`` closed frames, or one of at least ``min_neutral_run`` that
    an open mouth has ended. Waiting longer cannot change it (the loop stops holding frames)."""
    p = params
    tracked = [f for f in frames if f.tracked]
    runs = _closed_runs(tracked, p)
    if any(len(r) >= p.neutral_frames for r in runs):
        return True
    ended = runs[:-1] if tracked and closed(tracked[-1], p) else runs
    return any(len(r) >= p.min_neutral_run for r in ended) or len(tracked) >= p.neutral_search


def calibrate(
    frames: list[FrameResult],
    frame_range: tuple[int, int] | None = None,
    params: CalibrationParams = DEFAULT,
) -> Calibration:
    """The neutral from ``frames``: the first closed-mouth frames, or the tracked frames
    numbered ``frame_range`` = (first, last), inclusive."""
    if frame_range is not None:
        first, last = frame_range
        used = [f for f in frames if first <= f.frame <= last and f.tracked]
        if not used:
            raise CalibrationError(f"no tracked frame between {first} and {last} to calibrate on")
    else:
        used = neutral_frames(frames, params)
        if not used:
            raise CalibrationError("no tracked frame to calibrate on")
    points = {n: tuple(np.median([f.points[n] for f in used], axis=0).tolist()) for n in POINT_NAMES}
    mw0 = float(np.hypot(*np.subtract(points["corner_right"], points["corner_left"])))
    faces = [c[:3] + (c[3] if c[3] is not None else np.nan,) for c in (_face_centre(f) for f in used) if c]
    return Calibration(
        points=points,
        mw0=mw0,
        mns0=params.mns_per_mw * mw0,
        frames=(int(used[0].frame), int(used[-1].frame)),
        closed=all(closed(f, params) for f in used),
        face=tuple(np.median(faces, axis=0).tolist()) if len(faces) == len(used) else None,
        roll0=float(np.median([_roll(f.points) for f in used])),
        params=params,
    )


@dataclass
class HeadPose:
    """Similarity from the neutral head to a frame's: p = s R(roll) (q - c0) + c.

    Fields are arrays over frames: centre, centre0 (F, 2), scale, roll (F,); a
    single frame's pose has F = 1.
    """

    centre: np.ndarray  # the frame's face centre
    centre0: np.ndarray  # the neutral face centre
    scale: np.ndarray
    roll: np.ndarray  # radians, relative to neutral

    def from_neutral(self, points: np.ndarray) -> np.ndarray:
        """Inverse of to_neutral: neutral-frame pixels (F, N, 2) to the frames'."""
        c, s = np.cos(self.roll)[:, None], np.sin(self.roll)[:, None]
        d = np.asarray(points, float) - self.centre0[:, None, :]
        x, y = d[..., 0], d[..., 1]
        rotated = np.stack([c * x - s * y, s * x + c * y], axis=-1)
        return rotated * self.scale[:, None, None] + self.centre[:, None, :]

    def to_neutral(self, points: np.ndarray) -> np.ndarray:
        """Points (F, N, 2) of the frames mapped into the neutral frame's pixels."""
        c, s = np.cos(-self.roll)[:, None], np.sin(-self.roll)[:, None]
        d = (np.asarray(points, float) - self.centre[:, None, :]) / self.scale[:, None, None]
        x, y = d[..., 0], d[..., 1]
        return np.stack([c * x - s * y, s * x + c * y], axis=-1) + self.centre0[:, None, :]


def head_poses(frames: list[FrameResult], calibration: Calibration) -> HeadPose:
    """The head's pose in each of ``frames`` (tracked ones) relative to the neutral one.

    Translation, scale and roll from the tracker's head estimate (the face box moved
    by the similarity fitted to features of the upper face); a track with only face
    boxes takes the roll from the line through the lip corners, limited to the calibration's
    ``max_roll``.
    Without a face box the rotation turns about the corners' midpoint, which is left
    in place: its motion cannot be told from the lips' own.
    """
    n = len(frames)
    centre, centre0 = np.zeros((n, 2)), np.zeros((n, 2))
    scale, roll = np.ones(n), np.zeros(n)
    max_roll = calibration.params.max_roll
    for i, frame in enumerate(frames):
        p = frame.points
        roll[i] = np.clip(_roll(p) - calibration.roll0, -max_roll, max_roll)
        face = _face_centre(frame)
        if face is None or calibration.face is None:
            centre[i] = centre0[i] = 0.5 * (np.asarray(p["corner_left"]) + np.asarray(p["corner_right"]))
        else:
            centre[i] = face[:2]
            centre0[i] = calibration.face[:2]
            scale[i] = face[2] / calibration.face[2]
            if face[3] is not None and len(calibration.face) > 3 and np.isfinite(calibration.face[3]):
                roll[i] = face[3] - calibration.face[3]
    return HeadPose(centre, centre0, scale, roll)


def head_pose(frame: FrameResult, calibration: Calibration) -> HeadPose:
    """The head's pose in one frame (see head_poses)."""
    return head_poses([frame], calibration)

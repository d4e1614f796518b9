"""Control points to MPEG-4 FAPs: the analysis half of the paper's "simple system of
linear equations" (section 2.2), in MPEG-4 terms (MPEG-4 Visual, ISO/IEC 14496-2, and its FAP units).

Each supported FAP is the displacement of one control point from its neutral
position, along one axis of the face, in the FAP's unit (MNS or MW of the neutral
face, divided by 1024). Before the conversion the head's motion (translation,
scale, small roll) is removed, so only the lips' own motion is left.

Face axes: the face's own left is the image's right in ordinary footage (the
image's left with ``mirrored`` selfie footage); up is the image's -y.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..analysis.tracker import FrameResult
from ..names import POINT_NAMES
from .calibration import Calibration, CalibrationParams, HeadPose, calibrate, head_poses
from .dynamics import DynamicsParams, fill_gaps, filter_channels
from .retarget import Mapping, load_mapping


@dataclass(frozen=True)
class FapDef:
    number: int
    name: str
    unit: str  # "MNS" or "MW"
    bidirectional: bool
    #: The control point that measures it: a tracker point name, or "left_corner" /
    #: "right_corner" for the face's own corners.
    point: str
    #: The face axis of the FAP's + direction: "up", "down", "left" or "right".
    direction: str


#: The FAPs the tracker measures. Inner corners are not tracked apart from the outer
#: ones, so FAPs 6, 7, 12 and 13 take the outer corners' motion, as 53, 54, 59, 60 do
#: (players also copy one of a pair to the other).
FAPS: tuple[FapDef, ...] = (
    FapDef(3, "open_jaw", "MNS", False, "outer_lower", "down"),
    FapDef(4, "lower_t_midlip", "MNS", True, "inner_upper", "down"),
    FapDef(5, "raise_b_midlip", "MNS", True, "inner_lower", "up"),
    FapDef(6, "stretch_l_cornerlip", "MW", True, "left_corner", "left"),
    FapDef(7, "stretch_r_cornerlip", "MW", True, "right_corner", "right"),
    FapDef(12, "raise_l_cornerlip", "MNS", True, "left_corner", "up"),
    FapDef(13, "raise_r_cornerlip", "MNS", True, "right_corner", "up"),
    FapDef(51, "lower_t_midlip_o", "MNS", True, "outer_upper", "down"),
    FapDef(52, "raise_b_midlip_o", "MNS", True, "outer_lower", "up"),
    FapDef(53, "stretch_l_cornerlip_o", "MW", True, "left_corner", "left"),
    FapDef(54, "stretch_r_cornerlip_o", "MW", True, "right_corner", "right"),
    FapDef(59, "raise_l_cornerlip_o", "MNS", True, "left_corner", "up"),
    FapDef(60, "raise_r_cornerlip_o", "MNS", True, "right_corner", "up"),
)
FAP_NUMBERS = tuple(f.number for f in FAPS)
FAP_BY_NUMBER = {f.number: f for f in FAPS}


def corner_names(mirrored: bool) -> dict[str, str]:
    """Tracker point names of the face's own left and right corners."""
    if mirrored:
        return {"left_corner": "corner_left", "right_corner": "corner_right"}
    # Ordinary footage: the subject's left corner is on the image's right.
    return {"left_corner": "corner_right", "right_corner": "corner_left"}


def face_vector(direction: str, mirrored: bool) -> np.ndarray:
    """Unit image vector (x right, y down) of a face direction."""
    left = np.array([-1.0, 0.0]) if mirrored else np.array([1.0, 0.0])
    return {
        "up": np.array([0.0, -1.0]),
        "down": np.array([0.0, 1.0]),
        "left": left,
        "right": -left,
    }[direction]


@lru_cache(maxsize=2)
def _projection(mirrored: bool) -> np.ndarray:
    """(len(FAPS), 6, 2): for each FAP, its + direction at its control point, zero elsewhere,
    so that FAPs = displacements (F, 6, 2) contracted with it."""
    names = corner_names(mirrored)
    out = np.zeros((len(FAPS), len(POINT_NAMES), 2))
    for i, fap in enumerate(FAPS):
        out[i, POINT_NAMES.index(names.get(fap.point, fap.point))] = face_vector(fap.direction, mirrored)
    return out


_MNS_UNIT = np.array([f.unit == "MNS" for f in FAPS])
_UNIDIRECTIONAL = np.array([not f.bidirectional for f in FAPS])


def faps_from_points(
    points: np.ndarray, calibration: Calibration, pose: HeadPose | None = None, mirrored: bool = False
) -> np.ndarray:
    """FAP values (F, len(FAPS)) in FAPU, unrounded, of control points (F, 6, 2) in
    POINT_NAMES order; ``pose`` removes the head's motion (None: it has not moved)."""
    points = np.asarray(points, float)
    if pose is not None:
        points = pose.to_neutral(points)
    neutral = np.array([calibration.points[n] for n in POINT_NAMES], float)
    values = np.einsum("fpk,npk->fn", points - neutral, _projection(mirrored))
    values /= np.where(_MNS_UNIT, calibration.mns0, calibration.mw0) / 1024.0
    values[:, _UNIDIRECTIONAL] = np.maximum(values[:, _UNIDIRECTIONAL], 0.0)
    return values


def points_to_faps(
    points: dict[str, tuple[float, float]],
    calibration: Calibration,
    pose: HeadPose | None = None,
    mirrored: bool = False,
) -> dict[int, float]:
    """FAP number -> value (FAPU, unrounded) of one frame's control points."""
    array = np.array([[points[n] for n in POINT_NAMES]], float)
    values = faps_from_points(array, calibration, pose, mirrored)[0]
    return {n: float(v) for n, v in zip(FAP_NUMBERS, values, strict=True)}


def track_faps(
    frames: list[FrameResult], calibration: Calibration, mirrored: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Raw FAPs of every frame of a track: ``(values (F, len(FAPS)), known (F, len(FAPS)) bool)``.

    Untracked frames are NaN, and so are the FAPs of points the feedback loop found
    occluded (a frame's ``occluded``): their places were held, not seen, so the
    dynamics bridge them from the frames around (dynamics.fill_gaps)."""
    values = np.full((len(frames), len(FAPS)), np.nan)
    tracked = np.array([f.tracked for f in frames], bool)
    used = [f for f, t in zip(frames, tracked, strict=True) if t]
    if used:
        points = np.array([[f.points[n] for n in POINT_NAMES] for f in used], float)
        values[tracked] = faps_from_points(points, calibration, head_poses(used, calibration), mirrored)
    for i, frame in enumerate(frames):
        if tracked[i] and frame.occluded:
            values[i, fap_columns(frame.occluded, mirrored)] = np.nan
    return values, np.isfinite(values)


@lru_cache(maxsize=64)
def fap_columns(points: tuple[str, ...], mirrored: bool = False) -> np.ndarray:
    """The FAP columns (FAP_NUMBERS order) that control points ``points`` (tracker names) measure."""
    measured = _projection(mirrored)[:, [POINT_NAMES.index(n) for n in points if n in POINT_NAMES]]
    return np.flatnonzero(np.abs(measured).sum(axis=(1, 2)) > 0)


@dataclass(frozen=True)
class AnimationParams:
    """How a track becomes animation: calibration frames, mirroring, dynamics."""

    frame_range: tuple[int, int] | None = None  # neutral frames (inclusive); None: automatic
    mirrored: bool = False  # selfie footage: the face's left is the image's left
    dynamics: DynamicsParams = DynamicsParams()
    #: FAPs to shape-key weights: a built-in table name ("default", "arkit"), a file, or a Mapping.
    mapping: object = "default"
    #: How the neutral is found (the feedback loop's speaker model is calibrated by the same).
    calibration: CalibrationParams = field(default_factory=CalibrationParams)


def add_faps(
    document: dict,
    frame_range: tuple[int, int] | None = None,
    mirrored: bool = False,
    dynamics: DynamicsParams | None = None,
    mapping: Mapping | str | None = "default",
    calibration: CalibrationParams | None = None,
) -> np.ndarray:
    """Calibrate on a track document and add its FAPs and weights; returns the filtered
    (F, len(FAPS)) FAP values. The neutral is ``frame_range`` (first, last) when given, else
    the feedback loop's when the document records one, else found (calibration.calibrate).

    Adds at top level ``"calibration"``, ``"dynamics"``, ``"faps_supported"``,
    ``"mirrored"`` and ``"mapping"``; per frame ``"faps"`` (FAP number -> integer,
    filtered, every frame: lost frames are bridged), ``"faps_raw"`` (tracked frames
    only) and ``"weights"`` (shape-key name -> float, from the filtered FAPs through
    ``mapping``; None leaves weights out). Nothing that was there is renamed.
    """
    dynamics = dynamics or DynamicsParams()
    frames = document["frames"]
    # The FAPs of what the file holds (its rounded points): a track calibrated again from its
    # file gives the same FAPs as when it was written.
    results = [FrameResult.from_json(f) for f in frames]
    if frame_range is None:
        # The feedback loop's neutral when it ran: the FAPs then start from the neutral its
        # model was calibrated on (as the live link's do), not from one found again on the
        # points it corrected.
        loop = (document.get("feedback") or {}).get("calibration_frames")
        frame_range = tuple(loop) if loop else None
    calibration = calibrate(results, frame_range, calibration or CalibrationParams())
    raw, known = track_faps(results, calibration, mirrored)
    tracked = np.array([r.tracked for r in results], bool)
    filled = fill_gaps(raw, known)
    filtered = filter_channels(filled, float(document.get("fps") or 25.0), dynamics)
    for fap in FAPS:
        if not fap.bidirectional:
            column = FAP_NUMBERS.index(fap.number)
            np.maximum(filtered[:, column], 0.0, out=filtered[:, column])
    document["calibration"] = calibration.to_json()
    document["dynamics"] = dynamics.to_json()
    document["mirrored"] = bool(mirrored)
    document["faps_supported"] = list(FAP_NUMBERS)
    if mapping is not None:
        table = mapping if isinstance(mapping, Mapping) else load_mapping(mapping)
        weights = np.round(table.apply(filtered, FAP_NUMBERS), 4).tolist()
        document["mapping"] = table.name
        for frame, row in zip(frames, weights, strict=True):
            frame["weights"] = dict(zip(table.names, row, strict=True))
    keys = [str(n) for n in FAP_NUMBERS]
    filtered_ints = np.rint(filtered).astype(np.int64).tolist()
    raw_ints = np.rint(np.nan_to_num(raw)).astype(np.int64).tolist()
    for i, frame in enumerate(frames):
        frame["faps"] = dict(zip(keys, filtered_ints[i], strict=True))
        if tracked[i]:  # what was measured (an occluded point's FAPs were not)
            frame["faps_raw"] = {k: v for k, v, m in zip(keys, raw_ints[i], known[i], strict=True) if m}
    return filtered


def recalibrate(document: dict, animation: AnimationParams) -> np.ndarray:
    """Calibrate a track again (another neutral range, mapping or filter): what add_faps
    added is taken off, then added anew. Returns the filtered FAPs."""
    for key in ("calibration", "dynamics", "mirrored", "faps_supported", "mapping"):
        document.pop(key, None)
    for frame in document["frames"]:
        for key in ("faps", "faps_raw", "weights"):
            frame.pop(key, None)
    a = animation
    return add_faps(document, a.frame_range, a.mirrored, a.dynamics, a.mapping, a.calibration)

"""The feedback loop (paper Fig. 1 and 7, section 4): the 3-D model checks every point.

After the neutral frames have calibrated the face, each tracked frame goes through

1. **Camera alignment** (once): the pinhole camera that puts the rig's mouth feature
   points on the tracked neutral points (camera.align_camera); per frame it moves with
   the head as the tracker measures it (:class:`FrameCamera`).
2. **Model prediction**: the rig's lip curves (lipmodel.LipModel) posed by the FAPs of
   eight control coordinates and projected. The coordinates are fitted to every snake
   point of both contours (robust least squares), with the model's own semantics as
   priors: lips keep their thickness, the two sides move alike. The paper's
   observation sets how much each contour is trusted: the outer one when the mouth is
   wide open, the inner one when it is closed or protruded. The neutral's own shape is
   learnt at calibration, so the model starts exactly on the speaker's mouth.
3. **Error measure**: per control point, its distance to where the model fitted without
   it puts it (vertical for the mid-lip points, as in the paper; both axes for the
   corners), in MNS. Which points are out is decided first, as the fewest whose removal
   makes the rest agree with the model (a chi-square test of each hypothesis), so that
   one bad point does not make its neighbours look bad.
4. **Correction**: a point beyond the threshold (and well beyond the spread of the
   model's prediction) is re-segmented in a zoomed region of
   interest, with tuning parameters chosen from what is there (a highlight, a beard,
   teeth or a dark gap: the model's ray cast and the pixels tell); the re-run is
   taken when it agrees with the model, the tracked point kept when a plain re-run
   confirms it (one tuned for a failure that lands on the tracked point did not see past
   it), and otherwise the model's point is taken. One pass, no iteration.
5. **Evidence**: the correction is kept only when it agrees better than the tracked
   point with the model and with the neighbouring frames, and the pixels (this speaker's lip
   and skin hues, LipEvidence) do not speak against it (a corner moved off the lips, an outer
   point pulled in across lip or pushed out across skin, an open mouth opened further across
   lip), it is not the model's point lowering the inner upper lip (the model's upper lip
   keeps the neutral's thickness), and it does not jump from where the previous frame
   trusted the point by more than the point's limit beyond the tracked point's own move
   (that is the model moving, not the lips); else the tracked point stays.
6. **Occlusion**: a lip part showing no lips where both the tracker and the previous
   frame put it is hidden: its points are held, marked ``occluded``, until it shows.
7. **Confidence**: how far the neutral can be trusted scales the threshold and the reach
   of a correction (LipFeedback._confidence).

Every point's report says why it was changed or kept (PointCheck.reason).

The loop is causal: frames wait only until the neutral is known (at most
``CalibrationParams.neutral_search`` frames), then each is checked as it comes.
"""

from __future__ import annotations

import math
import mmap
from dataclasses import dataclass, field, replace
from enum import IntEnum

import cv2
import numpy as np

from ..analysis import small
from ..analysis.face import MouthPrior
from ..analysis.kernels import kernel
from ..analysis.kmeans import LIPS, KMeansParams, classify
from ..analysis.lux import HueSpace
from ..analysis.tracker import FEATURE_POINTS, FrameResult
from ..model.calibration import (
    Calibration,
    CalibrationError,
    CalibrationParams,
    HeadPose,
    calibrate,
    closed,
    head_pose,
    neutral_settled,
)
from ..model.camera import PinholeCamera, align_camera
from ..model.faps import FAP_NUMBERS, FAPS, faps_from_points
from ..model.lipmodel import SAMPLES, LipModel, MeshCaster, ModelError, RayCaster
from ..model.retarget import Mapping, default_rig_mapping
from ..model.rig import DEFAULT_RIG, Rig, RigError, load_rig
from ..names import PAPER_POINTS, POINT_NAMES


class U(IntEnum):
    """The eight coordinates the model is fitted in (neutral-frame pixels): both corners'
    x and y, then the four mid-lip points' y (their x is the corners' midpoint)."""

    LEFT_X = 0
    LEFT_Y = 1
    RIGHT_X = 2
    RIGHT_Y = 3
    OUTER_UPPER = 4
    OUTER_LOWER = 5
    INNER_UPPER = 6
    INNER_LOWER = 7


#: The curve each mid-lip point lies on (index into lipmodel.CURVES).
CURVE_OF = {"outer_upper": 0, "outer_lower": 1, "inner_upper": 2, "inner_lower": 3}


#: The groups of snake rows the hypotheses leave out: each control point's, and the
#: whole inner contour's.
GROUPS = POINT_NAMES + ("inner",)


#: Each control point's row in the (6, 2) arrays (POINT_NAMES order).
_POINT_INDEX = {n: i for i, n in enumerate(POINT_NAMES)}
#: Rows of each control point's Jacobian: both axes of a corner, a mid-lip point's ordinate.
_JAC_ROWS = np.array([2.0 if n.startswith("corner") else 1.0 for n in POINT_NAMES])


@dataclass(frozen=True)
class FeedbackParams:
    """Tuning of the loop. Distances are in MNS of the neutral face (about 0.4 of its
    mouth width): 0.25 MNS is about 10 % of the mouth width."""

    enabled: bool = True
    #: A point farther than this from the model is bad (scaled by the contour's trust:
    #: x (0.5 + trust), trust in 0.5..1).
    threshold: float = 0.25
    #: A re-run is accepted within this fraction of the limit from the model.
    agree: float = 0.5
    #: A plain re-run within this of the tracked point confirms it (the model was wrong).
    confirm: float = 0.08
    #: Spread of a snake point around the model (before trust), and of the priors. A
    #: curve's snake points are not independent (the snake's own smoothness ties them), so
    #: each counts for less than one measurement would: 0.05 let a failure that bends one
    #: curve (a highlight, a beard) pull the model with it (TUNING.md).
    point_sigma: float = 0.07
    min_sigma: float = 0.5  # pixels
    thickness_sigma: float = 0.15
    #: A neutral's upper and lower lip as thick as real lips are (fractions of its mouth
    #: width: the 3rd to 97th percentiles of the 71 closed annotated dev photos; the dev clips'
    #: reference tracks' medians, 0.055-0.172 and 0.12-0.25, lie inside) are believed; a lip
    #: outside is a neutral whose inner contour was likely missed: the thickness sigma is
    #: multiplied by loose_thickness, only the paper's four outer points are judged and none
    #: is moved but to hold an occluded one (measured: TUNING.md).
    plausible_lips: tuple[tuple[float, float], tuple[float, float]] = ((0.034, 0.206), (0.048, 0.262))
    loose_thickness: float = 4.0
    #: Outside these multiples of the model's lip thickness, the neutral is no model of this
    #: speaker's lips at all (a lip of no thickness: the inner contour sat on the outer one):
    #: the loop checks and reports but corrects nothing (measured: TUNING.md).
    usable_thickness: tuple[float, float] = (0.3, 3.0)
    symmetry_sigma: float = 0.2
    #: A weak pull toward the neutral (so a coordinate whose rows are all out stays defined).
    rest_sigma: float = 1.0
    #: Snake points this close to a corner (fraction of the width) are not fitted: the
    #: curves are steep there and the corner is measured on its own.
    end_margin: float = 0.1
    #: Openness (inner gap / mouth width) above which the mouth counts as wide open.
    wide_open: float = 0.2
    #: A lip tracked thinner than this fraction of its neutral thickness means the inner
    #: contour lies on the outer one (an inner snake that slid onto the lip's edge: a real
    #: lip keeps some thickness); that frame's inner points get the least trust, so they
    #: cannot pull the model onto the outer points.
    pressed_thickness: float = 0.25
    #: Focal length of the aligned camera in pixels (None: camera.NORMAL_FOCAL).
    focal: float | None = None
    #: What leaving a point out must gain in misfit (chi-square) to be believed, and
    #: the largest misfit one snake point can add (in sigmas).
    exclusion_cost: float = 16.0
    row_cap: float = 3.0
    #: The model may move no control coordinate farther than this from the track (MNS):
    #: beyond, it is no longer a correction but a guess.
    max_correction: float = 0.8
    #: A point is bad only this many standard deviations of the model's prediction away.
    significance: float = 1.5
    #: At most this many points of a frame are corrected.
    max_bad: int = 3
    #: A lip part shows less than this fraction of its neutral lip evidence, both where the
    #: tracker and where the previous frame put it: hidden (a hand, a finger, a microphone).
    occluded_evidence: float = 0.3
    #: Lips whose hue stands out from the skin beside them by less than this (LUX hue
    #: levels) give no evidence: occlusion is not judged.
    min_hue_contrast: float = 6.0
    #: A point is held at most this many frames (half a second at 25 fps: the mouth moves on
    #: while hidden); then the tracker's is taken again, and the part is not held again until
    #: its lips have shown (a lasting patch, a beard, is no passing occluder).
    max_hold: int = 12
    #: Neighbouring frames further apart than this say nothing about a point's place (the
    #: previous frame, for holding an occluded point) ...
    max_gap: int = 2
    #: ... and a point trusted longer ago than this (frames) says nothing about where a
    #: correction should put it (the model's own motion since is allowed for). Trusted: a
    #: point within this fraction of its limit from the model.
    trust_age: int = 50
    trusted: float = 0.5
    #: Below this confidence in the speaker model (LipFeedback._confidence) the loop
    #: corrects nothing; above, its threshold grows and its reach shrinks as the
    #: confidence falls.
    min_confidence: float = 0.25
    #: A neutral with the mouth not quite closed is trusted this much less (its inner contour
    #: and its lower lip are a guess at the closed mouth).
    open_neutral: float = 0.7
    #: A corrected corner must show at least this share of the tracked corner's lip evidence
    #: just inside it.
    corner_evidence: float = 0.7
    #: An outer lip point is moved inward only across skin, outward only across lip: the band
    #: of the mouth's middle between it and the correction shows less than ``edge_skin`` of its
    #: lip part's neutral lip evidence (the tracked point lay off the lips), or at least that
    #: (the corrected point lies on them). A move in across more lip than that was, on the dev
    #: clips, a model of thinner lips pulling a right point off the lip's edge (TUNING.md). An
    #: inner point of a mouth the tracker has open is not moved to open it further across that
    #: much lip (the tracked point is on the lip's inner edge).
    edge_skin: float = 0.3
    #: A lip part is judged only when at least this share of its pixels is reddish (lip or skin).
    min_seen: float = 0.25
    #: A point is re-segmented in a region zoomed to at least this many pixels tall (at most 4x).
    zoom_height: int = 96


@dataclass
class PointCheck:
    point: str
    distance_mns: float
    action: str  # "kept", "resegmented" or "replaced"
    model: tuple[float, float]  # the model's position (frame pixels)
    context: str | None = None  # what the re-run was tuned for
    tracked: tuple[float, float] | None = None  # where the tracker had it, when it changed
    reason: str = ""  # why it was changed or kept, for a person auditing the loop

    def to_json(self) -> dict:
        out = {
            "point": self.point,
            "distance_mns": round(float(self.distance_mns), 4),
            "action": self.action,
            "model": [round(float(self.model[0]), 2), round(float(self.model[1]), 2)],
            "reason": self.reason,
        }
        if self.context:
            out["context"] = self.context
        if self.tracked is not None:
            out["tracked"] = [round(float(self.tracked[0]), 2), round(float(self.tracked[1]), 2)]
        return out


#: The lip parts whose evidence is judged, and the part each control point belongs to.
PARTS = ("upper lip", "lower lip", "left corner", "right corner")
PART_OF = {
    "corner_left": "left corner",
    "corner_right": "right corner",
    "outer_upper": "upper lip",
    "inner_upper": "upper lip",
    "outer_lower": "lower lip",
    "inner_lower": "lower lip",
}


def _part_hues(
    image: np.ndarray, points: dict, hue_space: HueSpace, rows: tuple[float, float] | None = None
) -> tuple[list[np.ndarray], np.ndarray] | None:
    """LUX hues of the lip parts (PARTS order) where ``points`` put them, and of the skin
    beside the mouth (both cheeks); None for a mouth too small to tell. With ``rows`` (two
    ordinates, frame pixels), the hues of the mouth's middle between them come last."""
    p = {k: np.asarray(v, float) for k, v in points.items()}
    left, right = p["corner_left"], p["corner_right"]
    width = float(np.hypot(*(right - left)))
    if not np.isfinite(width) or width < 6.0:
        return None
    h, w = image.shape[:2]
    ys = [v[1] for v in p.values()] + list(rows or ())
    x0, x1 = (
        int(max(0, min(left[0], right[0]) - 0.6 * width)),
        int(min(w, max(left[0], right[0]) + 0.6 * width)),
    )
    y0, y1 = int(max(0, min(ys) - 0.3 * width)), int(min(h, max(ys) + 0.3 * width))
    if x1 - x0 < 4 or y1 - y0 < 4:
        return None
    _, hue, _ = hue_space.lux(np.ascontiguousarray(image[y0:y1, x0:x1]))

    def box(xa, xb, ya, yb) -> np.ndarray:
        # Plain ints (np.clip on a Python number takes numpy's slow path: most of this box's cost).
        cw, ch = x1 - x0, y1 - y0
        xa, xb = min(max(int(round(xa)) - x0, 0), cw), min(max(int(round(xb)) - x0 + 1, 0), cw)
        ya, yb = min(max(int(round(ya)) - y0, 0), ch), min(max(int(round(yb)) - y0 + 1, 0), ch)
        return hue[ya:yb, xa:xb].ravel()

    mid = 0.5 * (left[0] + right[0])
    half = 0.2 * width

    def band(top: float, bottom: float) -> np.ndarray:
        top, bottom = min(top, bottom), max(top, bottom)
        pad = max(0.0, 1.0 - 0.5 * (bottom - top))  # at least two rows
        return box(mid - half, mid + half, top - pad, bottom + pad)

    r, ry = 0.12 * width, 0.05 * width
    parts = [
        band(p["outer_upper"][1], p["inner_upper"][1]),
        band(p["inner_lower"][1], p["outer_lower"][1]),
        box(left[0] + 0.04 * width, left[0] + 0.18 * width, left[1] - ry, left[1] + ry),
        box(right[0] - 0.18 * width, right[0] - 0.04 * width, right[1] - ry, right[1] + ry),
    ]
    if rows is not None:
        parts.append(band(*rows))
    cheeks = [
        box(
            c[0] + side * 0.45 * width - r,
            c[0] + side * 0.45 * width + r,
            c[1] - 0.1 * width - r,
            c[1] - 0.1 * width + r,
        )
        for c, side in ((left, -1), (right, 1))
    ]
    skin = np.concatenate(cheeks)
    if skin.size == 0 or any(part.size == 0 for part in parts):
        return None
    return parts, skin


class LipEvidence:
    """How much lip shows where the lips should be, from this speaker's own colours.

    At the neutral: the lips' LUX hue and the skin's beside the mouth, and per lip part
    (PARTS) the share of its pixels on the lips' side of the midpoint between them. In a
    frame: the same share, the midpoint taken from the frame's own skin (so a change of
    light moves both), as a fraction of the neutral's. A hand or a finger over a lip
    takes it to about 0."""

    def __init__(
        self,
        contrast: float,
        neutral_share: np.ndarray,
        min_seen: float,
        hue_space: HueSpace,
    ):
        self.contrast, self.neutral_share, self.min_seen = contrast, neutral_share, min_seen
        self.hue_space = hue_space  # the neutral's (its face's balance), for every frame

    @classmethod
    def from_neutral(
        cls, images: list[np.ndarray], results: list[FrameResult], min_contrast: float, min_seen: float
    ):
        # The face's gains are set once it is followed (face.skin_balance): any frame's that has them.
        spaces = [r.hue_space for r in results]
        hue_space = next((h for h in spaces if h.balance is not None), spaces[0])
        measured = [_part_hues(image, r.points, hue_space) for image, r in zip(images, results, strict=True)]
        measured = [m for m in measured if m is not None]
        if not measured:
            return None
        lips = np.concatenate([np.concatenate(parts) for parts, _ in measured])
        skin = np.concatenate([s for _, s in measured])
        lips, skin = lips[lips < 255.0], skin[skin < 255.0]
        if lips.size == 0 or skin.size == 0:
            return None
        lips, skin = float(np.median(lips)), float(np.median(skin))
        contrast = skin - lips
        if contrast < min_contrast:
            return None
        evidence = cls(contrast, np.ones(len(PARTS)), min_seen, hue_space)
        shares = np.array([evidence._shares(parts, s) for parts, s in measured])
        with np.errstate(all="ignore"):
            share = np.array([np.nanmedian(c) if np.isfinite(c).any() else np.nan for c in shares.T])
        # A part that shows little lip at the neutral (a corner in shadow, lips too thin to
        # sample) cannot lose it: never judged.
        evidence.neutral_share = np.where(share >= 0.2, share, np.nan)  # NaN stays NaN
        return evidence

    def _shares(self, parts: list[np.ndarray], skin: np.ndarray) -> np.ndarray:
        """Per part, the share of lip among its reddish pixels: teeth, the mouth's cavity and
        shadows (hue 255: not reddish, or too dark) are neither lip nor skin, so an open
        mouth loses no evidence; NaN where too few reddish pixels are left to tell."""
        reddish = skin[skin < 255.0]
        if reddish.size == 0:
            return np.full(len(parts), np.nan)
        split = float(np.median(reddish)) - 0.5 * self.contrast
        out = np.full(len(parts), np.nan)
        for k, part in enumerate(parts):
            seen = part[part < 255.0]
            if seen.size >= max(3, self.min_seen * part.size):
                out[k] = float((seen < split).mean())
        return out

    def measure(self, image: np.ndarray, points: dict) -> np.ndarray | None:
        """Each part's share of lip pixels against the neutral's (NaN: not judged)."""
        measured = _part_hues(image, points, self.hue_space)
        if measured is None:
            return None
        return self._shares(*measured) / self.neutral_share

    def between(self, image: np.ndarray, points: dict, name: str, y: float) -> float:
        """The share of lip pixels in the mouth's middle between mid-lip point ``name`` and
        ordinate ``y``, against its lip part's at the neutral (NaN: not judged)."""
        measured = _part_hues(image, points, self.hue_space, (points[name][1], y))
        if measured is None:
            return float("nan")
        parts, skin = measured
        share = self._shares(parts[-1:], skin)[0]
        return float(share / self.neutral_share[PARTS.index(PART_OF[name])])


@dataclass
class ModelFit:
    """The model fitted to one frame, in neutral-frame pixels."""

    u: np.ndarray  # the eight control coordinates (LipFeedback._coordinates)
    trust: dict[str, float]  # "outer", "inner": 0.5 (little) .. 1 (full)
    points: dict[str, np.ndarray]  # the model's six control points
    #: Each control point as the model fitted without it puts it (the check's reference).
    predicted: dict[str, np.ndarray]
    measured: np.ndarray  # (6, 2) the tracked points, POINT_NAMES order
    distance: dict[str, float]  # tracked to predicted, MNS
    limits: dict[str, float]  # beyond this a point is bad, MNS
    bad: list[str]  # the points found bad, worst first
    #: Why a point beyond its limit is not bad (name -> words), for its report.
    spared: dict[str, str] = field(default_factory=dict)


class FrameCamera:
    """The aligned camera moved with the head in one frame: the head's similarity in the
    image (HeadPose) applied after the projection, undone before casting rays."""

    def __init__(self, camera: PinholeCamera, pose: HeadPose):
        self.camera, self.pose = camera, pose

    def project(self, points: np.ndarray) -> np.ndarray:
        pix, _ = self.camera.project(points)
        return self.pose.from_neutral(pix[None])[0]

    def rays(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.camera.rays(self.pose.to_neutral(np.asarray(pixels, float)[None])[0])


def _curves(result: FrameResult) -> list[np.ndarray]:
    """The tracked outer upper, outer lower, inner upper, inner lower curves (n, 2)."""
    out = []
    for poly in (result.outer, result.inner):
        n = (len(poly) + 2) // 2
        upper = poly[:n]
        lower = np.concatenate([poly[:1], poly[n:][::-1], poly[n - 1 : n]])
        out += [upper, lower]
    return out


def _thickness(u: np.ndarray) -> np.ndarray:
    """The upper and lower lip's thickness at the middle, from coordinates U."""
    return np.array([u[U.INNER_UPPER] - u[U.OUTER_UPPER], u[U.OUTER_LOWER] - u[U.INNER_LOWER]])


@dataclass
class _Proposal:
    """A correction proposed for a bad point (LipFeedback.check): the candidate in the
    frame and in the neutral frame (None: none, the tracked point stays), the action and
    the report's words for how it was found."""

    candidate: np.ndarray | None
    neutral: np.ndarray | None
    action: str
    how: str


def _recentre_mid_points(result: FrameResult, report: list) -> None:
    """A corner moved: the mid-lip points belong at the new middle of the mouth, where the
    tracker puts it (moved by the head's turn: FrameResult.middle_shift)."""
    left, right = result.points["corner_left"][0], result.points["corner_right"][0]
    x_mid = 0.5 * (left + right) + result.middle_shift * (right - left)
    for check, curve in zip(report[2:], _curves(result), strict=True):
        if check.action == "occluded":
            continue  # held where it was
        x, y = result.points[check.point]
        if check.action == "kept":
            y = float(np.interp(x_mid, curve[:, 0], curve[:, 1]))
        result.points[check.point] = (float(x_mid), y)


class LipFeedback:
    """The calibrated model of one shot: camera, lip curves, and the per-frame check."""

    def __init__(
        self,
        model: LipModel,
        calibration: Calibration,
        neutral: list[FrameResult],
        width: int,
        height: int,
        params: FeedbackParams,
        mirrored: bool = False,
        caster: RayCaster | None = None,
        images: list[np.ndarray] | None = None,
    ):
        """``neutral``: the tracked neutral frames, and ``images`` their pictures (for the
        speaker's lip colours: without them occlusion is not judged)."""
        self.model, self.calibration, self.params, self.mirrored = model, calibration, params, mirrored
        self.caster = caster
        #: The previous checked frame's final points (frame, (6, 2) neutral-frame pixels).
        self.previous: tuple[int, np.ndarray] | None = None
        self.held: dict[str, int] = {}  # frames each point has been held in a row
        self.spent: set[str] = set()  # lip parts held their longest, not held again until seen
        #: Per point, the last frame where it was trusted and its place (neutral-frame pixels).
        self.trusted: dict[str, tuple[int, np.ndarray]] = {}
        self.evidence = (
            LipEvidence.from_neutral(images, neutral, params.min_hue_contrast, params.min_seen)
            if images
            else None
        )
        # In mirrored footage the image's left corner is the face's left (8.3).
        feature = dict(FEATURE_POINTS)
        if mirrored:
            feature["corner_left"], feature["corner_right"] = "8.3", "8.4"
        # Aligned on the paper's four points: a closed mouth's inner points are the least
        # sure of the neutral's (where exactly the lips meet).
        rig_points = np.array([model.feature(feature[n]) for n in PAPER_POINTS])
        image_points = np.array([calibration.points[n] for n in PAPER_POINTS])
        self.camera, self.alignment_rms = align_camera(
            rig_points, image_points, width, height, mirrored, params.focal
        )
        self.mns = calibration.mns0
        # The model the loop checks against is not limited to the keys' range (weight
        # 1): a clamped model would call every point beyond the rig's reach bad.
        coef, gain, offset, lo, _ = model.mapping.matrix(FAP_NUMBERS)
        self._mapping = (coef, gain, offset, lo, np.inf)
        # The keys the checked FAPs do not drive (the outer-lip FAPs' keys) keep their rest
        # weight in every pose: folded into the neutral, so that a pose is the product of the
        # driven keys alone (25 of the default rig's 45).
        offsets = (model.offsets @ self.camera.rotation.T).reshape(len(model.offsets), -1)
        self._driven = np.abs(coef).sum(axis=1) > 0
        rest = np.maximum(offset, lo)[~self._driven] @ offsets[~self._driven]
        self._cam0 = self.camera.to_camera(model.neutral) + rest.reshape(-1, 3)
        self._cam_offsets = offsets[self._driven]
        self._driven_mapping = tuple(a[self._driven] for a in (coef, gain, offset, lo))
        # The coordinates-to-FAPs map is linear but for the one-sided FAPs (open_jaw,
        # never negative): measured on a wide-open mouth, where every FAP is two-sided.
        self._one_sided = np.array([not f.bidirectional for f in FAPS])
        self._fap_floor = np.where(self._one_sided, 0.0, -np.inf)  # what a FAP may not go below
        origin = (
            self._coordinates(calibration.points) + np.array([0, 0, 0, 0, 0, 10, 0, 10]) * calibration.mns0
        )
        batch = np.concatenate([origin[None], origin[None] + np.eye(8)])
        values = faps_from_points(self._points(batch), calibration, None, mirrored)
        self._fap_origin, self._fap_base, self._fap_jac = origin, values[0], (values[1:] - values[0]).T
        self.neutral_u = self._coordinates(calibration.points)
        # The speaker's own neutral shape: what the tracked neutral curves differ from the
        # rig's, per sample, added to the model from now on.
        base = self._project(self._weights(self.neutral_u[None]))[0]
        self.shape = np.zeros((4, SAMPLES))
        rows = []
        for result in neutral:
            pose = head_pose(result, calibration)
            curves = [pose.to_neutral(c[None])[0] for c in _curves(result)]
            rows.append(
                [np.interp(base[k, :, 0], c[:, 0], c[:, 1]) - base[k, :, 1] for k, c in enumerate(curves)]
            )
        if rows:
            self.shape = np.median(np.array(rows), axis=0)
        # The neutral's lips against real lips (and, for a lip of no thickness at all, the
        # rig's): a neutral whose inner contour was missed (a mouth that was not quite closed,
        # say) gives lips of implausible thickness; then the thickness priors, learnt from it,
        # are loosened and the inner points are not corrected. (Against the rig's lips, whose
        # upper lip is thicker than most speakers', half the dev clips were judged so.)
        x_mid = 0.5 * (self.neutral_u[U.LEFT_X] + self.neutral_u[U.RIGHT_X])
        rig = _model_points(base[None], x_mid)[0, :, 1]  # POINT_NAMES order
        rig_thickness = np.array([rig[4] - rig[2], rig[3] - rig[5]])
        nu = self.neutral_u
        self.neutral_thickness = _thickness(nu)
        ratio = self.neutral_thickness / np.maximum(rig_thickness, 1e-6)
        lips = _lips(calibration)
        plausible = _real_lips(lips, params)
        self.thickness_scale = 1.0
        self.checked = list(POINT_NAMES)  # the points the loop judges (and may correct)
        self.correcting = True  # whether it may move a judged point (else it only holds occluded ones)
        #: The neutral's lips are no model of real lips (so it corrects nothing): a later
        #: neutral may be measured again (FeedbackLoop).
        self.lips_doubted = False
        self.unchecked_reason = ""
        self.notes: list[str] = []
        if images and self.evidence is None:
            self.notes.append(
                "occlusion is not judged: the neutral's lips hardly differ in hue from the skin"
            )
        ulo, uhi = params.usable_thickness
        if not ((ratio >= ulo) & (ratio <= uhi)).all():
            self.thickness_scale = params.loose_thickness
            self.checked = []
            self.unchecked_reason = "the neutral is no model of these lips"
            self.lips_doubted = True
            self.notes.append(
                "the neutral's lips are {:.1f} and {:.1f} times as thick as the model's: the neutral "
                "is no model of these lips, so no point is corrected".format(*ratio)
            )
        elif not plausible:
            self.thickness_scale = params.loose_thickness
            # The four outer points are still judged (a lip part that vanishes is occluded),
            # but none is moved: on the dev clips such a model's replacements and re-runs put
            # more right points wrong than wrong points right, clean or with failures painted.
            self.checked = list(PAPER_POINTS)
            self.correcting = False
            self.unchecked_reason = "the neutral's inner contour is doubtful"
            self.lips_doubted = True
            self.notes.append(
                "the neutral's lips are {:.2f} and {:.2f} of its mouth width thick, beyond real lips': "
                "its inner contour is doubtful, so its four outer points are judged (occlusion) but no "
                "point is corrected".format(*lips)
            )
        self.confidence, why = self._confidence(neutral)
        if self.confidence < params.min_confidence and self.checked:
            self.checked = []
            self.unchecked_reason = f"the speaker model is too unsure ({why})"
            self.notes.append(
                f"the speaker model's confidence is {self.confidence:.2f} ({why}): no point is corrected"
            )
        self._hypotheses = _hypotheses(self.checked)
        self._priors = self._make_priors()

    def _confidence(self, neutral: list[FrameResult]) -> tuple[float, str]:
        """How far the loop may trust its model of this speaker, 0..1, and why: the part of
        the loop's threshold left over by the neutral's own uncertainty, the scatter of the
        neutral frames' points about their median (a mouth that moved or was partly missed
        while calibrating, the head's motion badly followed); less for a neutral that was
        not closed. (How well the rig's mouth fits the neutral is no doubt: the speaker's
        own shape is learnt from it.)"""
        names = list(POINT_NAMES)
        median = np.array([self.calibration.points[n] for n in names])
        scatter = []
        for result in neutral:
            pose = head_pose(result, self.calibration)
            points = pose.to_neutral(np.array([[result.points[n] for n in names]], float))[0]
            scatter.append(np.hypot(*(points - median).T))
        spread = float(np.median(scatter)) / self.mns if len(scatter) >= 2 else 0.0
        confidence = float(np.clip(1.0 - spread / self.params.threshold, 0.0, 1.0))
        why = f"the neutral frames' points scatter by {spread:.2f} MNS"
        if not self.calibration.closed:
            confidence *= self.params.open_neutral
            why += ", the mouth not closed"
        return confidence, why

    def _make_priors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows of the priors (A, b, sigma in pixels): the neutral lip thickness (upper,
        lower), left-right symmetry of the corners, a weak pull to the rest pose (which
        keeps every coordinate defined)."""
        p, nu = self.params, self.neutral_u
        prior_a = np.zeros((12, 8))
        prior_b = np.zeros(12)
        prior_a[0, [U.INNER_UPPER, U.OUTER_UPPER]] = (1, -1)  # upper lip thickness
        prior_b[0] = nu[U.INNER_UPPER] - nu[U.OUTER_UPPER]
        prior_a[1, [U.OUTER_LOWER, U.INNER_LOWER]] = (1, -1)  # lower lip thickness
        prior_b[1] = nu[U.OUTER_LOWER] - nu[U.INNER_LOWER]
        prior_a[2, [U.LEFT_Y, U.RIGHT_Y]] = (1, -1)  # both corners raised alike
        prior_b[2] = nu[U.LEFT_Y] - nu[U.RIGHT_Y]
        prior_a[3, [U.LEFT_X, U.RIGHT_X]] = (1, 1)  # both corners stretched alike (mirror image)
        prior_b[3] = nu[U.LEFT_X] + nu[U.RIGHT_X]
        prior_a[4:] = np.eye(8)
        prior_b[4:] = nu
        thickness = p.thickness_sigma * self.thickness_scale
        prior_s = np.array([thickness] * 2 + [p.symmetry_sigma] * 2 + [p.rest_sigma] * 8) * self.mns
        return prior_a, prior_b, np.maximum(prior_s, 2 * p.min_sigma)  # a difference of two points

    # -- the model ------------------------------------------------------------------

    @staticmethod
    def _coordinates(points: dict) -> np.ndarray:
        """The eight fitted coordinates: both corners (x, y), then the four mid-lip y."""
        p = points
        return np.array(
            [
                *p["corner_left"],
                *p["corner_right"],
                p["outer_upper"][1],
                p["outer_lower"][1],
                p["inner_upper"][1],
                p["inner_lower"][1],
            ],
            float,
        )

    @staticmethod
    def _points(u: np.ndarray) -> np.ndarray:
        """(B, 6, 2) control points of coordinates (B, 8), POINT_NAMES order."""
        mid = 0.5 * (u[:, 0] + u[:, 2])
        out = np.empty((len(u), 6, 2))
        out[:, 0] = u[:, 0:2]
        out[:, 1] = u[:, 2:4]
        out[:, 2:, 0] = mid[:, None]
        out[:, 2:, 1] = u[:, 4:8]
        return out

    def _weights(self, u: np.ndarray) -> np.ndarray:
        faps = faps_from_points(self._points(u), self.calibration, None, self.mirrored)
        coef, gain, offset, lo, hi = self._mapping
        return np.clip(gain * (faps @ coef.T) + offset, lo, hi)

    def _project(self, weights: np.ndarray) -> np.ndarray:
        """(B, 4, SAMPLES, 2) model curves in neutral-frame pixels, left to right."""
        # Posing and the camera's rotation are both linear: one product in camera space.
        cam = self._cam0 + (weights[:, self._driven] @ self._cam_offsets).reshape(len(weights), -1, 3)
        pix = self.camera.focal * cam[..., :2] / cam[..., 2:] + self.camera.centre
        pix = pix.reshape(len(weights), 4, SAMPLES, 2)
        return pix[:, :, ::-1] if self.mirrored else pix

    def curves(self, u: np.ndarray) -> np.ndarray:
        """The model's curves for coordinates (B, 8), with the speaker's neutral shape."""
        pix = self._project(self._weights(u))
        pix[..., 1] += self.shape
        return pix

    def linearised(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The curves (4, SAMPLES, 2) at coordinates ``u`` (8,) and their derivatives
        (4, SAMPLES, 2, 8), by the chain rule: coordinates -> FAPs (linear, FAP 3 one-sided)
        -> weights (affine, each key one-sided) -> camera space (linear) -> pixels. At a
        one-sided switch (a key at exactly zero) the two sides are averaged."""
        coef, gain, offset, lo = self._driven_mapping
        faps = self._fap_base + (u - self._fap_origin) @ self._fap_jac.T  # unclipped, linear
        d_faps = self._fap_jac * np.where(self._one_sided, _side(faps), 1.0)[:, None]
        pre = gain * (np.maximum(faps, self._fap_floor) @ coef.T) + offset
        d_weights = (_side(pre - lo) * gain)[:, None] * (coef @ d_faps)  # (keys, 8)
        weights = np.maximum(pre, lo)
        cam = self._cam0 + (weights @ self._cam_offsets).reshape(-1, 3)
        d_cam = (self._cam_offsets.T @ d_weights).reshape(-1, 3, 8)
        z = cam[:, 2:3]
        pix = self.camera.focal * cam[:, :2] / z + self.camera.centre
        d_pix = self.camera.focal * (
            d_cam[:, :2] / z[:, :, None] - (cam[:, :2] / z**2)[:, :, None] * d_cam[:, 2:3]
        )
        pix, d_pix = pix.reshape(4, SAMPLES, 2), d_pix.reshape(4, SAMPLES, 2, 8)
        if self.mirrored:
            pix, d_pix = pix[:, ::-1], d_pix[:, ::-1]
        pix = pix.copy()
        pix[..., 1] += self.shape
        return pix, d_pix

    # -- the check ------------------------------------------------------------------

    def fit(self, result: FrameResult, pose: HeadPose, forced: tuple[str, ...] = ()) -> ModelFit:
        """The model that best explains the tracked contours of ``result``; ``forced``
        points are taken as bad whatever they measure (a distant receiver asked). In
        stages: how far each contour is trusted, the least-squares rows (snake points,
        corners, priors), the points out (hypotheses, then one by one), and where the model
        puts the bad ones exactly."""
        curves = np.stack(_curves(result))  # (4, n, 2): the four curves have the snake's length
        points = np.array([result.points[n] for n in POINT_NAMES])
        flat = pose.to_neutral(np.concatenate([curves.reshape(-1, 2), points])[None])[0]
        tracked, measured = flat[: -len(points)].reshape(curves.shape), flat[-len(points) :]
        u0 = self._coordinates(dict(zip(POINT_NAMES, measured, strict=True)))
        trust = self._trust(u0)
        fit = self._rows(u0, tracked, measured, trust)
        bad = self._first_out(fit, forced)
        bad, steps, points = self._one_by_one(fit, bad)
        # A point is bad when it is out, far enough from the model to matter and well
        # beyond the spread of the prediction, and the model without the points out is
        # still a mouth.
        p, distance, limits = self.params, fit.distance, fit.limits
        no_mouth = not fit.plausible(steps[:1])[0] and not forced
        if no_mouth:
            bad = []
        spared = {}
        for n in POINT_NAMES:
            if distance[n] <= limits[n]:
                continue
            if no_mouth:
                spared[n] = "the model fitted to the rest is no mouth"
            elif distance[n] <= p.significance * fit.spread[n]:
                spared[n] = (
                    f"within {p.significance:g} spreads of the model's prediction ({fit.spread[n]:.2f} MNS)"
                )
            elif n not in bad:
                if n.startswith("corner") and any(m.startswith("corner") for m in bad):
                    why = "the other corner is out (this one is held by symmetry alone)"
                else:
                    why = fit.stopped or "leaving it out does not make the rest agree"
                spared[n] = f"not singled out: {why}"
        bad = [n for n in bad if n in forced or (distance[n] > limits[n] and n not in spared)]
        if bad:
            # Where the model puts the bad points: its curves evaluated exactly (the fit may
            # have crossed a key's switch from one side to the other), and judged again.
            exact = _model_points(self.curves((u0 + steps[0])[None]), fit.x_mid)[0]
            points = dict(zip(POINT_NAMES, exact, strict=True))
            for n in bad:
                fit.predicted[n] = points[n]
                distance[n] = _distance(n, measured[_POINT_INDEX[n]], points[n]) / self.mns
            bad = [n for n in bad if n in forced or distance[n] > limits[n]]
        return ModelFit(u0 + steps[0], trust, points, fit.predicted, measured, distance, limits, bad, spared)

    def _trust(self, u0: np.ndarray) -> dict[str, float]:
        """How far the outer and the inner contour are trusted (0.5 little .. 1 full): a
        wide-open mouth's outer contour is sure and its inner one not, a closed or pursed
        mouth's the other way round; lips pressed thinner than the neutral's hide the inner
        contour."""
        p = self.params
        u = u0.tolist()  # scalars: Python's arithmetic, not numpy's per-call overhead
        width = max(1e-6, math.hypot(u[U.RIGHT_X] - u[U.LEFT_X], u[U.RIGHT_Y] - u[U.LEFT_Y]))
        openness = max(0.0, (u[U.INNER_LOWER] - u[U.INNER_UPPER]) / width)
        protrusion = min(max((1.0 - width / self.calibration.mw0) / 0.15, 0.0), 1.0)
        trust_outer = 0.5 + 0.5 * min(1.0, openness / p.wide_open)
        trust_inner = 0.5 + 0.5 * max(1.0 - min(1.0, openness / p.wide_open), protrusion)
        if (_thickness(u0) < p.pressed_thickness * self.neutral_thickness).any():
            trust_inner = 0.5
        return {"outer": trust_outer, "inner": trust_inner}

    def _rows(
        self, u0: np.ndarray, tracked: np.ndarray, measured: np.ndarray, trust: dict[str, float]
    ) -> _FitRows:
        """The least-squares rows in the step du = u - u0 (the snake points inside each curve,
        weighted by their contour's trust; the corners; the priors), linearised once at the
        measured coordinates (the model is nearly linear over a frame's motion), and which
        rows belong to each point."""
        p = self.params
        trust_outer, trust_inner = trust["outer"], trust["inner"]
        # Rows: the interior snake points of each curve, then the corners.
        snake = tracked  # (4, n, 2)
        span = np.maximum(snake[:, -1:, 0] - snake[:, :1, 0], 1e-6)
        t_all = (snake[..., 0] - snake[:, :1, 0]) / span
        inside = (t_all > p.end_margin) & (t_all < 1 - p.end_margin)
        curve_of = np.nonzero(inside)[0]  # curve by curve: the order of queries[select]
        xs, ys, ts = snake[..., 0][inside], snake[..., 1][inside], t_all[inside]
        # Spreads in pixels, never under min_sigma: a small mouth's points are no finer.
        trust_of = np.array([trust_outer, trust_outer, trust_inner, trust_inner])
        sigma = np.maximum(p.point_sigma / trust_of[curve_of] * self.mns, p.min_sigma)
        corner_sigma = max(p.point_sigma * self.mns, p.min_sigma)
        n_measured = len(xs) + 4
        prior_a, prior_b, prior_s = self._priors

        x_mid = 0.5 * (measured[0, 0] + measured[1, 0])
        # The snake points' abscissae, and (last column) the mouth's middle.
        queries = np.concatenate([np.where(inside, snake[..., 0], np.nan), np.full((4, 1), x_mid)], 1)
        select = np.concatenate([inside, np.zeros((4, 1), bool)], 1)
        base, d_base = self.linearised(u0)
        at, d_at = _interp_linearised(base, d_base, queries)
        model_y, jac = at[select], d_at[select]  # (n_points,), (n_points, 8)
        # How the model's control points move with the coordinates (for their spread).
        point_jac = {
            "corner_left": 0.5 * (d_base[0, 0] + d_base[1, 0]),
            "corner_right": 0.5 * (d_base[0, -1] + d_base[1, -1]),
        }
        for name, k in CURVE_OF.items():
            point_jac[name] = d_at[k, -1][None]  # (1, 8): the ordinate only
        # The six control points as linear functions of the step du: (6, 2) + (6, 2, 8) du.
        linear_points = np.empty((6, 2))
        linear_jac = np.zeros((6, 2, 8))
        for i, name in enumerate(POINT_NAMES):
            if name.startswith("corner"):
                end = 0 if name == "corner_left" else -1
                linear_points[i] = 0.5 * (base[0, end] + base[1, end])
                linear_jac[i] = point_jac[name]
            else:
                linear_points[i] = (x_mid, at[CURVE_OF[name], -1])
                linear_jac[i, 1] = point_jac[name][0]
        a = np.vstack([jac / sigma[:, None], np.eye(8)[:4] / corner_sigma, prior_a / prior_s[:, None]])
        b = np.concatenate(
            [
                (ys - model_y) / sigma,
                (measured[:2].ravel() - u0[:4]) / corner_sigma,
                (prior_b - prior_a @ u0) / prior_s,
            ]
        )
        # Each control point is checked against the model fitted without it: without its
        # own rows (the middle of its curve; a corner and the curve ends next to it), so
        # that the rest of the mouth and the priors say where it should be. One row of
        # ``members`` per group (GROUPS order), over the rows of ``a``.
        n = len(ts)
        members = np.zeros((len(GROUPS), len(a)), bool)
        members[0, :n], members[0, n : n + 2] = ts < 0.25, True
        members[1, :n], members[1, n + 2 : n + 4] = ts > 0.75, True
        middle = np.abs(ts - 0.5) < 0.3
        for name, k in CURVE_OF.items():
            members[_POINT_INDEX[name], :n] = middle & (curve_of == k)
        members[-1] = members[_POINT_INDEX["inner_upper"]] | members[_POINT_INDEX["inner_lower"]]
        groups = dict(zip(GROUPS, members, strict=True))
        # A model less sure of this speaker judges more leniently and reaches less far.
        threshold = p.threshold * (2.0 - self.confidence)
        limits = {}
        for name in POINT_NAMES:
            if name.startswith("corner"):
                limits[name] = threshold * (0.5 + min(trust_outer, trust_inner))
            else:
                limits[name] = threshold * (0.5 + (trust_outer if name.startswith("outer") else trust_inner))
        return _FitRows(
            rows=_LeastSquares(a, b, n_measured),
            n_rows=len(b),
            groups=groups,
            members=members,
            u0=u0,
            measured=measured,
            x_mid=x_mid,
            point_jac=point_jac,
            linear_points=linear_points,
            linear_jac=linear_jac,
            limits=limits,
            reach=p.max_correction * self.confidence * self.mns,
            tolerance=0.05 * self.mns,
        )

    def _first_out(self, fit: _FitRows, forced: tuple[str, ...]) -> list[str]:
        """Which points are out at first: the fewest whose removal makes the rest agree with
        the model (a chi-square test of each hypothesis, exclusion_cost per point left out),
        over no point, every point, every pair but the two corners, and the whole inner
        contour (its halves fail together when the inner snake misses). When the whole
        frame fits within one exclusion_cost, no hypothesis can win. ``forced``: these."""
        p, rows = self.params, fit.rows
        hypotheses, incidence = self._hypotheses
        chosen: tuple[str, ...] = tuple(forced)
        if not forced:
            # All hypotheses in one solve; the first, no point out, keeps every row.
            keep = (incidence @ fit.members == 0).astype(float)
            steps = rows.solve(keep)
            misfit, plausible = rows.misfit(steps, keep, p.row_cap), fit.plausible(steps)
            if misfit[0] >= p.exclusion_cost or not plausible[0]:
                cost = misfit + p.exclusion_cost * incidence.sum(axis=1)
                cost[~plausible] = np.inf
                chosen = hypotheses[int(np.argmin(cost))]
        fit.out = np.zeros(fit.n_rows, bool)
        for n in chosen:
            fit.out |= fit.groups[n]
        return [m for n in chosen for m in (("inner_upper", "inner_lower") if n == "inner" else (n,))]

    def _one_by_one(self, fit: _FitRows, bad: list[str]) -> tuple[list[str], np.ndarray, dict]:
        """Then each remaining point against the model fitted without it and without the
        points already out; the worst beyond its limit (and well beyond the spread of its
        prediction) goes out, and so on, at most max_bad in all. The points out, the steps
        of the last fits (the first without any of them) and the model's control points."""
        p, rows, measured, index = self.params, fit.rows, fit.measured, _POINT_INDEX
        distance, spread, predicted = fit.distance, fit.spread, fit.predicted
        while True:
            # With one corner out, the other is only held by the symmetry prior: it is
            # not judged then (the width of the mouth would be the model's guess).
            corner_out = any(n.startswith("corner") for n in bad)
            good = [n for n in POINT_NAMES if n not in bad and not (n.startswith("corner") and corner_out)]
            keep = np.array([~fit.out] + [~(fit.out | fit.groups[n]) for n in good], float)
            steps, cov = rows.solve_with_covariance(keep)
            # Linear predictions, to judge (the exact curves come at the end).
            model = fit.linear_points + np.einsum("pcu,bu->bpc", fit.linear_jac, steps)  # (1 + good, 6, 2)
            points = dict(zip(POINT_NAMES, model[0], strict=True))
            spreads = fit.spreads(cov) / self.mns  # (1 + good, 6)
            for i, n in enumerate(good):
                predicted[n] = model[1 + i, index[n]]
                distance[n] = _distance(n, measured[index[n]], predicted[n]) / self.mns
                spread[n] = float(spreads[1 + i, index[n]])
            judged = [n for n in good if n in self.checked and distance[n] > p.significance * spread[n]]
            worst = max(judged, key=lambda n: distance[n] / fit.limits[n]) if judged else None
            if worst is None or distance[worst] <= fit.limits[worst]:
                break
            if len(bad) >= p.max_bad:
                fit.stopped = f"{p.max_bad} points of the frame are out already"
                break
            if not fit.plausible(steps[1 + good.index(worst)][None])[0]:
                fit.stopped = "the model without it is no mouth"
                break  # the model without it is no mouth: it cannot judge this point
            bad.append(worst)
            fit.out |= fit.groups[worst]
        for n in POINT_NAMES:  # the points out are predicted by the model fitted without them all
            if n not in good:
                predicted[n] = points[n]
                distance[n] = _distance(n, measured[index[n]], points[n]) / self.mns
                spread[n] = float(spreads[0, index[n]])
        return bad, steps, points

    def recheck(self, image: np.ndarray, result: FrameResult, names: list[str]) -> list[PointCheck]:
        """Re-process ``names`` in ``result`` (a receiver's ROI request): re-segmented in a
        zoomed region, else replaced by the model's; the report of those points."""
        report = self.check(image, result, forced=tuple(n for n in POINT_NAMES if n in names))
        return [c for c in report if c.point in names]

    def check(self, image: np.ndarray, result: FrameResult, forced: tuple[str, ...] = ()) -> list[PointCheck]:
        """Check ``result`` against the model; correct its points in place. Returns the
        per-point report (every control point, in POINT_NAMES order), each with its reason.

        A correction must be borne out by the evidence: it is kept only when it lies nearer
        the model *and* nearer where the neighbouring frames put the point than the tracked
        point does (the model's point with the offset the point had from it when last
        trusted, at most ``trust_age`` frames ago), and, for a corner, when the pixels do not
        speak against it (a corner moved off the lips), and when it does not jump from where
        the previous frame trusted the point by more than the limit beyond the tracked point's
        own move; otherwise the tracker's point stays. A lip part that shows no lip where it should
        is occluded: its points are held where the previous frame had them (moved with the
        head) until the lips show again."""
        p = self.params
        pose = head_pose(result, self.calibration)
        fit = self.fit(result, pose, forced)
        names = list(POINT_NAMES)
        model_frame = pose.from_neutral(np.array([[fit.predicted[n] for n in names]]))[0]
        # The previous frame's final points, in the neutral frame: the neighbouring evidence.
        previous = None
        if self.previous is not None and 0 < result.frame - self.previous[0] <= p.max_gap:
            previous = self.previous[1]
        # The face's own landmarks are evidence the model has to agree with: a model out of
        # register with the face (a head pose the similarity cannot follow, a turn, a bad
        # neutral) corrects nothing, and a corner is only replaced by one nearer the face's.
        prior = None
        if result.landmarks is not None:
            prior = MouthPrior.from_landmarks(result.landmarks, result.mouth_geometry)
        off_face = prior is not None and prior.disagreement(dict(zip(names, model_frame, strict=True)))
        hidden, evidence = self._occluded(image, result, pose, previous, fit.bad) if not forced else ({}, {})
        report = []
        continuous: set[str] = set()  # kept: the tracked point went on from its trusted place
        for i, name in enumerate(names):
            distance, limit = fit.distance[name], fit.limits[name]
            check = PointCheck(name, distance, "kept", tuple(model_frame[i]))
            bad = name in fit.bad
            if bad or distance <= limit:
                verdict = f"{distance:.2f} MNS from the model ({'beyond' if bad else 'within'} {limit:.2f})"
            else:
                verdict = (
                    f"{distance:.2f} MNS from the model (beyond {limit:.2f}, not bad: {fit.spared[name]})"
                )
            if name in hidden:
                check.action, check.tracked = "occluded", result.points[name]
                held = pose.from_neutral(previous[i][None, None])[0, 0]
                result.points[name] = (float(held[0]), float(held[1]))
                check.reason = f"occluded: {hidden[name]}; held where frame {self.previous[0]} had it"
            elif name not in self.checked and not forced:
                check.reason = f"{verdict}; not corrected: {self.unchecked_reason}"
            elif off_face:
                check.reason = f"{verdict}; not corrected: the model is off the face ({off_face})"
            elif not bad:
                check.reason = verdict
            elif not self.correcting and not forced:
                check.reason = f"{verdict}; not corrected: {self.unchecked_reason}"
            elif not _nearer_the_face(prior, name, model_frame[i], result.points[name]):
                check.reason = (
                    f"{verdict}; kept: the model's corner is further from the face's than the tracked one"
                )
            else:
                check.context = self._context(image, result, name, pose, fit.u)
                proposal = self._proposal(image, result, fit, pose, i, model_frame[i], check.context, forced)
                if proposal.candidate is None:
                    check.reason = f"{verdict}; kept: {proposal.how}"
                else:
                    accepted, why, jumped = self._borne_out(image, result, fit, i, proposal, previous, forced)
                    check.reason = f"{verdict}; {why}"
                    if jumped:
                        continuous.add(name)
                    if accepted:
                        check.action, check.tracked = proposal.action, result.points[name]
                        result.points[name] = (float(proposal.candidate[0]), float(proposal.candidate[1]))
            report.append(check)
        if evidence:
            for check in report:
                part = PART_OF[check.point]
                if part in evidence:
                    check.reason += f"; lip evidence {evidence[part]:.2f} of the neutral's"
        result.occluded = tuple(c.point for c in report if c.action == "occluded")
        if any(c.action in ("resegmented", "replaced") for c in report[:2]):
            _recentre_mid_points(result, report)
        if not forced:
            self._remember(result, report, fit, pose, continuous)
        return report

    def _proposal(
        self, image, result, fit: ModelFit, pose, i: int, model_point, context: str, forced
    ) -> _Proposal:
        """What a bad point could become: re-segmented in a zoomed region with the preset for
        ``context`` (when that lands near the model), else the model's point; or nothing,
        when a plain re-run lands on the tracked point (the model was wrong there)."""
        p, name = self.params, POINT_NAMES[i]
        distance, limit = fit.distance[name], fit.limits[name]
        found = resegment(image, result, name, model_point, context, p.zoom_height)
        to_model = to_tracked = np.inf
        if found is not None:
            f = pose.to_neutral(found[None, None])[0, 0]
            to_model = _distance(name, f, fit.predicted[name]) / self.mns
            to_tracked = float(np.hypot(*(f - fit.measured[i]))) / self.mns
        if to_model <= p.agree * limit:  # (no re-run: infinitely far)
            return _Proposal(found, f, "resegmented", f"re-segmented ({context})")
        # A re-run tuned for a failure (a highlight, teeth, a beard) that lands where the
        # tracker did was taken in by it as the tracker was: it confirms nothing.
        if context == "plain" and to_tracked <= p.confirm and distance <= 1.5 * limit and not forced:
            return _Proposal(None, None, "kept", f"the zoomed re-run ({context}) confirms the tracker")
        how = "replaced by the model's"
        if to_tracked <= p.confirm:
            how += f" (the zoomed re-run ({context}) lands on the tracked point)"
        return _Proposal(model_point, fit.predicted[name], "replaced", how)

    def _borne_out(
        self, image, result, fit: ModelFit, i: int, proposal: _Proposal, previous, forced
    ) -> tuple[bool, str, bool]:
        """Whether the evidence bears a proposed correction out (see check), the report's
        words for it, and whether it was refused for jumping from the previous frame's point
        (the tracked point went on from its trusted place)."""
        name, how, c = POINT_NAMES[i], proposal.how, proposal.neutral
        limit, tracked = fit.limits[name], fit.measured[i]  # in the neutral frame, as c
        if forced and name in forced:
            return True, f"{how}: asked for", False
        if _distance(name, c, fit.predicted[name]) >= _distance(name, tracked, fit.predicted[name]):
            return False, f"kept: {how} would lie no nearer the model", False
        if (
            proposal.action == "replaced"
            and name == "inner_upper"
            and proposal.candidate[1] > result.points[name][1]
        ):
            # The model's upper lip keeps the neutral's thickness; an opening mouth's thins,
            # so its inner upper point lies low (the open frames of the seven dev clips the
            # loop corrects on: 0.8-10.5 % of the mouth width below the reference's in the
            # median; painted, its moves down made 1 -> 24 points bad).
            return False, f"kept: {how} would lower the inner upper lip", False
        # The pixels are read (a LUX of the mouth) only for a correction still standing.
        if against := self._against_the_pixels(image, result, name, proposal.candidate):
            return False, f"kept: {how} goes against the pixels ({against})", False
        anchor = self._anchor(name, result.frame)
        if anchor is None:
            return False, "kept: no neighbouring frame to confirm the correction", False
        # Where the previous frame had the point: a correction that would move it from there
        # by more than the limit beyond the tracked point's own move is the model jumping away
        # from the lips, not the lips from the model (lips stuck on a failure while the mouth
        # moves on move less than that).
        if previous is not None and self._trusted_in(name, self.previous[0]):
            jump = _distance(name, c, previous[i]) / self.mns
            tracked_jump = _distance(name, tracked, previous[i]) / self.mns
            if jump > tracked_jump + limit:
                return (
                    False,
                    f"kept: {how} would jump {jump:.2f} MNS from frame "
                    f"{self.previous[0]}'s point, the tracked one {tracked_jump:.2f}",
                    True,
                )
        # Where the neighbouring frames put the point now: the model's point with the offset
        # the trusted point had from it then (the mouth has moved since, and the model with it).
        expected = fit.predicted[name] + anchor[1]
        to_prev = _distance(name, c, expected) / self.mns
        tracked_prev = _distance(name, tracked, expected) / self.mns
        if to_prev >= tracked_prev:
            return (
                False,
                f"kept: {how} would lie further from frame {anchor[0]}'s point "
                f"({to_prev:.2f} against {tracked_prev:.2f} MNS)",
                False,
            )
        return (
            True,
            f"{how}: nearer the model and frame {anchor[0]}'s point "
            f"({to_prev:.2f} against {tracked_prev:.2f} MNS)",
            False,
        )

    def _remember(
        self, result: FrameResult, report: list[PointCheck], fit: ModelFit, pose, continuous
    ) -> None:
        """What the next frames are checked against: this frame's final points, how long
        each has been held, and where each was last trusted."""
        p = self.params
        final = pose.to_neutral(np.array([[result.points[n] for n in POINT_NAMES]], float))[0]
        self.previous = (result.frame, final)
        for i, check in enumerate(report):
            self.held[check.point] = self.held.get(check.point, 0) + 1 if check.action == "occluded" else 0
            # The last place the point was trusted: the model agreed well (a point just
            # inside the limit may already carry a failure's pull), it was corrected, or
            # it went on from where it was trusted while the model jumped away (its offset
            # from the model is then the model's error, which the next frames allow for).
            if (
                check.action in ("resegmented", "replaced")
                or check.point in continuous
                or (
                    check.action == "kept"
                    and fit.distance[check.point] <= p.trusted * fit.limits[check.point]
                )
            ):
                self.trusted[check.point] = (result.frame, final[i] - fit.predicted[check.point])

    def _corner_off_lip(self, image, result, name: str, corner: np.ndarray) -> str:
        """Why a corrected corner would lie off the lips (empty: it would not): the lip
        evidence just inside it, against the tracked corner's (a model's corner pushed out
        onto the cheek has skin there)."""
        if self.evidence is None:
            return ""
        k = PARTS.index(PART_OF[name])
        moved = dict(result.points)
        moved[name] = (float(corner[0]), float(corner[1]))
        now, then = self.evidence.measure(image, moved), self.evidence.measure(image, result.points)
        if now is None or then is None or not np.isfinite(then[k]):
            return ""
        if not np.isfinite(now[k]) or now[k] < self.params.corner_evidence * then[k]:
            return f"lip evidence {now[k]:.2f} inside it against {then[k]:.2f}"
        return ""

    def _against_the_pixels(self, image, result, name: str, candidate) -> str:
        """Why the pixels speak against moving ``name`` to ``candidate`` (empty: they do not)."""
        candidate = np.asarray(candidate, float)
        if name.startswith("corner"):
            return self._corner_off_lip(image, result, name, candidate)
        return self._edge_crossed(image, result, name, float(candidate[1]))

    def _edge_crossed(self, image, result, name: str, y: float) -> str:
        """Why moving mid-lip point ``name`` to ordinate ``y`` would go against the pixels
        (empty: it would not): an outer point inward across lip (the tracked point is on the
        lips) or outward across skin (the corrected one would lie off them); an inner point of
        a mouth the tracker has open moved to open it further across lip (the tracked point is
        on the lip's inner edge). A mouth the tracker has shut may be opened whatever lies
        between: inside the mouth a tongue is as lip-hued as the lips."""
        if self.evidence is None:
            return ""
        inner = name.startswith("inner")
        if inner:
            opening = (y > result.points[name][1]) == (name == "inner_lower")
            if not opening or closed(result, self.calibration.params):
                return ""
        share = self.evidence.between(image, result.points, name, y)
        if not np.isfinite(share):
            return ""
        lip = share >= self.params.edge_skin
        if inner:
            return f"it would open an open mouth further across lip (evidence {share:.2f})" if lip else ""
        inward = (y > result.points[name][1]) == (name == "outer_upper")
        if inward and lip:
            return f"lip between it and the tracked point (evidence {share:.2f})"
        if not inward and not lip:
            return f"skin between it and the tracked point (evidence {share:.2f})"
        return ""

    def _trusted_in(self, name: str, frame: int) -> bool:
        """Whether ``name`` was trusted in ``frame`` (see check: kept near the model,
        corrected, or followed on from where it was trusted)."""
        trusted = self.trusted.get(name)
        return trusted is not None and trusted[0] == frame

    def _anchor(self, name: str, frame: int) -> tuple[int, np.ndarray] | None:
        """When ``name`` was last trusted and its offset then from the model's point (frame,
        neutral-frame pixels), if recently enough to say where it should be now: the
        neighbouring evidence a correction must agree with. (Not simply the previous frame:
        after a failure began, the previous frames carry the same error.)"""
        trusted = self.trusted.get(name)
        if trusted is None or not 0 <= frame - trusted[0] <= self.params.trust_age:
            return None
        return trusted

    def _occluded(self, image, result, pose, previous, bad) -> tuple[dict[str, str], dict[str, float]]:
        """The points whose lip part shows no lips (name -> why), and each part's lip
        evidence (part -> fraction of the neutral's). A part is hidden only when the lips
        are missing both where the tracker and where the previous frame put them (so a
        mouth that moved while hidden is found again as soon as it shows), and it becomes
        hidden only when the model also disagrees with one of its tracked points (``bad``):
        lips that look pale for a frame but are tracked where the model expects them are
        no occlusion. At most max_hold frames in a row. (The evidence returned is the
        larger of the two where the tracker's points alone do not show every part.)"""
        if self.evidence is None or previous is None:
            return {}, {}
        if not bad and not any(self.held.values()):
            return {}, {}  # nothing can become or stay hidden: not measured (it costs a millisecond)
        tracked = self.evidence.measure(image, result.points)
        if tracked is None:
            return {}, {}
        both = tracked
        if not (tracked >= self.params.occluded_evidence).all():
            # Only then can a part be hidden (a LUX of the mouth again: most of the check's cost).
            held_points = pose.from_neutral(previous[None])[0]
            held = self.evidence.measure(image, dict(zip(POINT_NAMES, held_points, strict=True)))
            if held is None:
                return {}, {}
            both = np.fmax(tracked, held)
        evidence = {part: float(both[k]) for k, part in enumerate(PARTS) if np.isfinite(both[k])}
        hidden = {}
        for part, value in evidence.items():
            names = [n for n in POINT_NAMES if PART_OF[n] == part]
            if value >= self.params.occluded_evidence:
                self.spent.discard(part)  # the lips show: a later occluder may be held again
                continue
            going_on = any(self.held.get(n, 0) > 0 for n in names)
            if part in self.spent or not (going_on or any(n in bad for n in names)):
                continue
            if any(self.held.get(n, 0) >= self.params.max_hold for n in names):
                self.spent.add(part)
                continue
            for name in names:
                hidden[name] = f"the {part} shows {value:.2f} of its neutral lip evidence"
        return hidden, evidence

    def _context(self, image, result, name, pose: HeadPose, u: np.ndarray) -> str:
        """What is at a bad point: the pixels, and the model's part under it (ray cast into
        the model posed at the fitted coordinates ``u``) where the pixels alone do not tell (a
        bright or dark spot at a lip point)."""
        x, y = result.points[name]
        width = result.mouth_width or 10.0
        r = max(3, int(0.08 * width))
        x0, y0 = max(0, int(x) - r), max(0, int(y) - r)
        patch = image[y0 : int(y) + r + 1, x0 : int(x) + r + 1].astype(np.float32)
        if patch.size == 0:
            return "plain"
        top, low = patch.max(axis=2), patch.min(axis=2)
        bright = float(((top > 190) & ((top - low) < 0.3 * top)).mean())
        dark = float((top < 0.35 * float(np.median(image[int(y)].max(axis=1)))).mean())
        if name.startswith("corner"):
            return "beard" if dark > 0.2 else "plain"
        inner = name.startswith("inner")
        hit = None  # the model's part under the point
        if self.caster is not None and (bright > 0.05 or (dark > 0.2 and not inner)):
            # Cast only where the part decides the answer: it costs more than the rest.
            weights = dict(zip(self.model.mapping.names, self._weights(u[None])[0].tolist(), strict=True))
            origins, directions = FrameCamera(self.camera, pose).rays(np.array([[x, y]]))
            hit = self.caster.cast(weights, origins, directions)[1][0]
        on_lip = hit == "lips" or (hit is None and not inner)
        if not on_lip and bright > 0.05:
            # Bright at an inner point, where the model has teeth or the mouth: teeth. (Where
            # the model has lip, the bright spot is on the lip: a highlight, below.)
            return "teeth"
        if (inner or hit in ("teeth", "cavity")) and dark > 0.2:
            return "dark_gap"
        if bright > 0.02:
            return "highlight"
        return "plain"


@dataclass(frozen=True)
class Preset:
    """Tuning of the zoomed re-run for one kind of trouble."""

    inpaint_bright: bool = False  # paint highlights and teeth over before the hue
    dark_threshold: float | None = None  # lambda of Eq. 2 (None: local)
    neighbourhood: int = 3  # k-means neighbourhood, zoomed pixels
    lip_boundary: float = 0.3
    close: int = 0  # close the lip map (fill small holes) with this kernel


PRESETS = {
    "plain": Preset(),
    # A highlight is a bright, colourless hole in the lip class: paint it over.
    "highlight": Preset(inpaint_bright=True, close=5),
    # A beard or shadow at a corner is dark: a high lambda keeps it out of the lips.
    "beard": Preset(dark_threshold=60.0, neighbourhood=3, lip_boundary=0.25),
    # Teeth are bright and colourless, a gap between them dark: both are mouth, not lip;
    # a low lambda and the plain lip class find where the lip ends.
    "teeth": Preset(dark_threshold=20.0, neighbourhood=3),
    "dark_gap": Preset(dark_threshold=20.0, neighbourhood=3),
}


def resegment(
    image: np.ndarray, result: FrameResult, name: str, model_xy, context: str, zoom_height: int = 96
) -> np.ndarray | None:
    """Find ``name`` again in a zoomed region around it and the model's position, with
    the preset for ``context``. Returns the new point (frame pixels) or None."""
    preset = PRESETS.get(context, PRESETS["plain"])
    x0, y0, x1, y1 = result.bbox
    width = max(8.0, x1 - x0)
    mx, my = model_xy
    tx, ty = result.points[name]
    margin = 0.25 * width
    if name.startswith("corner"):
        box = (min(tx, mx) - margin, y0 - 0.1 * width, max(tx, mx) + margin, y1 + 0.1 * width)
    else:
        box = (tx - margin, min(y0, ty, my) - 0.15 * width, tx + margin, max(y1, ty, my) + 0.15 * width)
    h, w = image.shape[:2]
    bx0, by0 = max(0, int(np.floor(box[0]))), max(0, int(np.floor(box[1])))
    bx1, by1 = min(w, int(np.ceil(box[2])) + 1), min(h, int(np.ceil(box[3])) + 1)
    if bx1 - bx0 < 4 or by1 - by0 < 4:
        return None
    zoom = float(np.clip(zoom_height / (by1 - by0), 1.0, 4.0))
    crop = image[by0:by1, bx0:bx1]
    if zoom > 1.0:
        crop = cv2.resize(crop, None, fx=zoom, fy=zoom, interpolation=cv2.INTER_CUBIC)
    if preset.inpaint_bright:
        top = crop.max(axis=2).astype(np.int32)
        low = crop.min(axis=2).astype(np.int32)
        mask = ((top > 180) & ((top - low) < 0.3 * top)).astype(np.uint8)
        if mask.any():
            mask = cv2.dilate(mask, np.ones((3, 3), np.uint8))
            crop = cv2.inpaint(crop, mask, 3, cv2.INPAINT_TELEA)
    luminance, hue, _ = result.hue_space.lux(crop, preset.dark_threshold)
    kmeans = KMeansParams(neighbourhood=preset.neighbourhood, lip_boundary=preset.lip_boundary)
    classes, _ = classify(hue, result.centres, kmeans)
    lip = (classes == LIPS).view(np.uint8)
    lip = cv2.morphologyEx(lip, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    if preset.close:
        lip = cv2.morphologyEx(lip, cv2.MORPH_CLOSE, np.ones((preset.close, preset.close), np.uint8))
    lip = lip > 0

    def to_zoom(x, y):
        return (x - bx0 + 0.5) * zoom - 0.5, (y - by0 + 0.5) * zoom - 0.5

    def to_frame(x, y):
        return (x + 0.5) / zoom - 0.5 + bx0, (y + 0.5) / zoom - 0.5 + by0

    zx, zy = to_zoom(tx, ty)
    zmx, zmy = to_zoom(mx, my)
    if name.startswith("corner"):
        rows = np.clip(np.round(zmy + np.arange(-2, 3) * zoom).astype(int), 0, lip.shape[0] - 1)
        found = []
        for r in rows:
            line = lip[r].astype(np.int8)
            edges = np.flatnonzero(np.diff(line) == (1 if name == "corner_left" else -1))
            if edges.size:
                e = edges[np.argmin(np.abs(edges - zmx))] + (1 if name == "corner_left" else 0)
                found.append(e)
        if not found:
            return None
        fx = float(np.median(found))
        col = lip[:, int(np.clip(round(fx + (2 if name == "corner_left" else -2)), 0, lip.shape[1] - 1))]
        fy = float(np.flatnonzero(col).mean()) if col.any() else zmy
        return np.array(to_frame(fx, fy))
    # Vertical points, in a few columns: the outer ones where the lip class starts or
    # ends (the edge nearest the model's); the inner ones at the inner edge of the lip
    # that the outer contour bounds (the run of lip pixels that ends at the outer
    # lower contour is the lower lip, whatever teeth or tongue lie above it), or, where
    # one run spans both lips (a closed mouth), at its darkest row.
    _, top = to_zoom(tx, result.points["outer_upper"][1])
    _, bottom = to_zoom(tx, result.points["outer_lower"][1])
    cols = np.clip(np.round(zx + np.arange(-2, 3) * zoom).astype(int), 0, lip.shape[1] - 1)
    found = []
    for c in cols:
        runs = _runs(lip[:, c], min_length=max(2, round(zoom)))
        if not runs:
            continue
        if name in ("outer_upper", "outer_lower"):
            edges = np.array([r[0] if name == "outer_upper" else r[1] for r in runs], float)
            found.append(edges[np.argmin(np.abs(edges - zmy))])
            continue
        upper_lip = min(runs, key=lambda r: abs(r[0] - top))
        lower_lip = min(runs, key=lambda r: abs(r[1] - bottom))
        if upper_lip == lower_lip:
            r0, r1 = upper_lip
            lo, hi = int(r0 + 0.2 * (r1 - r0)), int(r1 - 0.2 * (r1 - r0)) + 1
            found.append(float(lo + np.argmin(luminance[lo:hi, c])) if hi > lo else 0.5 * (r0 + r1))
        else:
            found.append(float(upper_lip[1] + 1 if name == "inner_upper" else lower_lip[0]))
    if not found:
        return None
    return np.array(to_frame(zx, float(np.median(found))))


def _runs(column: np.ndarray, min_length: int) -> list[tuple[int, int]]:
    """(first, last) rows of the runs of True in ``column`` at least ``min_length`` long."""
    padded = np.concatenate([[False], column, [False]]).astype(np.int8)
    change = np.flatnonzero(np.diff(padded))
    return [
        (int(s), int(e) - 1) for s, e in zip(change[::2], change[1::2], strict=True) if e - s >= min_length
    ]


#: How many models a loop builds on later neutrals that are doubted still (FeedbackLoop._neutral_again).
MAX_NEUTRAL_TRIES = 3


@dataclass
class FeedbackLoop:
    """The loop over a stream of frames: waits for the neutral, then checks each frame.

    ``push(image, result)`` returns the (image, result) pairs that are ready, in order;
    ``finish()`` returns the rest. Checked results carry ``feedback`` (list of
    PointCheck) and the status ``"corrected"`` when a point changed.
    """

    width: int
    height: int
    params: FeedbackParams = field(default_factory=FeedbackParams)
    rig: Rig | None = None
    model: LipModel | None = None
    mirrored: bool = False
    frame_range: tuple[int, int] | None = None
    #: How the neutral is found (the FAPs' own: AnimationParams.calibration); frames are held
    #: back at most ``neutral_search`` while waiting for it.
    calibration: CalibrationParams = field(default_factory=CalibrationParams)
    mapping: Mapping | None = None  # FAPs to this rig's keys (default: the rig's own)
    caster: RayCaster | None = None
    #: Whether frames held back (for the neutral) are kept whole, as the caller draws on them
    #: when they come back; else only the rows the loop reads of them (rows_read): 4K frames
    #: are 25-33 MB each, and up to CalibrationParams.neutral_search of them wait.
    whole_frames: bool = True
    feedback: LipFeedback | None = None
    note: str | None = None  # why frames went unchecked, if any did
    _waiting: list = field(default_factory=list)
    #: The neutral the FAPs are measured from: the first one found. (A model measured again
    #: on a later neutral checks the frames from then on; the animation does not jump.)
    neutral: Calibration | None = field(default=None, init=False)
    #: While the speaker model's neutral lips are doubted: the current run of closed-mouth
    #: frames (image, the tracker's result), a later neutral to measure the model on again.
    _closed_run: list = field(default_factory=list)
    #: Models built on a later neutral and still doubted (each costs a model's set-up, tens of
    #: milliseconds): after MAX_NEUTRAL_TRIES of them, the first neutral stays.
    _neutral_tries: int = 0

    def __post_init__(self):
        if self.model is None:
            self.rig = self.rig or load_rig(DEFAULT_RIG)
            # The model moves with the table that drives this rig's keys: the one given if
            # the rig has its keys, else the rig's own (its keys' reference magnitudes).
            mapping = self.mapping
            if mapping is None or any(n not in self.rig.shape_names for n in mapping.names):
                mapping = default_rig_mapping(self.rig.references) if self.rig.references else None
            if mapping is None:
                raise ModelError(
                    f"rig {self.rig.name!r}: no mapping table drives its shape keys, so the loop has no model"
                )
            try:
                self.model = LipModel.from_rig(self.rig, mapping)
                for name in FEATURE_POINTS.values():  # the camera is aligned on them
                    self.model.feature(name)
            except RigError as exc:  # a rig without the feature points the model is made of
                raise ModelError(str(exc)) from None
        if self.caster is None:
            self.caster = MeshCaster(self.model.rig)

    def push(self, image: np.ndarray, result: FrameResult) -> list[tuple[np.ndarray, FrameResult]]:
        if not self.params.enabled:
            return [(image, result)]
        if self.feedback is not None:
            self.apply(image, result)
            return [(image, result)]
        self._waiting.append((self._held(image, result), result))
        if self._neutral_known() or len(self._waiting) >= self.calibration.neutral_search:
            return self._release()
        return []

    def finish(self) -> list[tuple[np.ndarray, FrameResult]]:
        return self._release() if self._waiting else []

    def _held(self, image: np.ndarray, result: FrameResult) -> np.ndarray:
        """What of ``image`` a frame held back keeps (whole_frames)."""
        return image if self.whole_frames else rows_read(image, result)

    def describe(self) -> dict:
        """The loop's settings and calibration, for the track document."""
        p = self.params
        out: dict = {"enabled": bool(p.enabled), "threshold_mns": p.threshold}
        if self.feedback is not None:
            cam = self.feedback.camera
            out["camera"] = {
                "width": cam.width,
                "height": cam.height,
                "focal_px": round(cam.focal, 2),
                "position": [round(float(v), 5) for v in cam.position],
                "rotation": [[round(float(v), 6) for v in row] for row in cam.rotation],
                "alignment_rms_px": round(self.feedback.alignment_rms, 3),
            }
            out["calibration_frames"] = list(self.neutral.frames)
            if self.feedback.calibration is not self.neutral:
                out["model_frames"] = list(self.feedback.calibration.frames)  # measured again
            out["checked_points"] = list(self.feedback.checked)
            out["correcting"] = self.feedback.correcting
            out["confidence"] = round(self.feedback.confidence, 3)
            out["occlusion_judged"] = self.feedback.evidence is not None
        notes = ([self.note] if self.note else []) + (self.feedback.notes if self.feedback else [])
        if notes:
            out["notes"] = notes
        return out

    def apply(self, image: np.ndarray, result: FrameResult) -> None:
        if not result.tracked or self.feedback is None:
            return
        if self.feedback.lips_doubted and self.frame_range is None:
            self._neutral_again(image, result)
        result.feedback = self.feedback.check(image, result)
        if any(c.action != "kept" for c in result.feedback):
            result.status = "corrected"

    def _neutral_again(self, image: np.ndarray, result: FrameResult) -> None:
        """A neutral whose lips are no model of real lips (one misread while the speaker
        settled: a lower lip tracked into the chin, an inner contour missed) corrects
        nothing; a later run of closed-mouth frames (as the first neutral is found:
        CalibrationParams.min_neutral_run to neutral_frames of them) whose lips are real
        lips' becomes the model's neutral from then on."""
        p = self.calibration
        if self._neutral_tries >= MAX_NEUTRAL_TRIES:
            return
        if closed(result, p):
            # The tracker's own points (the check changes them in place).
            self._closed_run.append((self._held(image, result), replace(result, points=dict(result.points))))
            if len(self._closed_run) < p.neutral_frames:
                return
        run, self._closed_run = self._closed_run, []
        if len(run) < p.min_neutral_run:
            return
        results = [r for _, r in run]
        calibration = calibrate(results, None, p)
        if not _real_lips(_lips(calibration), self.params):
            return  # not worth a model's set-up (tens of milliseconds)
        first = self.feedback
        again = LipFeedback(
            self.model,
            calibration,
            results,
            self.width,
            self.height,
            self.params,
            self.mirrored,
            self.caster,
            images=[i for i, _ in run],
        )
        if again.lips_doubted or not again.checked:  # (a doubted model alone corrects nothing it judges)
            self._neutral_tries += 1
            return
        a, b = first.calibration.frames
        c, d = calibration.frames
        again.notes.insert(
            0,
            f"the neutral of frames {a}-{b} was no model of these lips ({first.unchecked_reason}): "
            f"measured again on frames {c}-{d}, from where points are corrected",
        )
        self.feedback = again

    def _neutral_known(self) -> bool:
        if self.frame_range is not None:
            return self._waiting[-1][1].frame >= self.frame_range[1]
        return neutral_settled([r for _, r in self._waiting], self.calibration)

    def _release(self) -> list[tuple[np.ndarray, FrameResult]]:
        waiting, self._waiting = self._waiting, []
        tracked = [r for _, r in waiting if r.tracked]
        try:
            calibration = calibrate(tracked, self.frame_range, self.calibration)
        except CalibrationError as exc:
            self.note = f"feedback off until a neutral is seen: {exc}"
            return waiting
        used = [
            (i, r)
            for i, r in waiting
            if r.tracked and calibration.frames[0] <= r.frame <= calibration.frames[1]
        ]
        self.neutral = calibration
        self.feedback = LipFeedback(
            self.model,
            calibration,
            [r for _, r in used],
            self.width,
            self.height,
            self.params,
            self.mirrored,
            self.caster,
            images=[i for i, _ in used],
        )
        for image, result in waiting:
            self.apply(image, result)
        return waiting


def _lips(calibration: Calibration) -> np.ndarray:
    """A neutral's upper and lower lip thickness at its mouth's middle, in its mouth widths."""
    return _thickness(LipFeedback._coordinates(calibration.points)) / max(calibration.mw0, 1e-6)


def _real_lips(lips: np.ndarray, params: FeedbackParams) -> bool:
    """Whether lips of these thicknesses (_lips) are as thick as real lips are
    (FeedbackParams.plausible_lips)."""
    return all(lo <= t <= hi for t, (lo, hi) in zip(lips, params.plausible_lips, strict=True))


def _nearer_the_face(prior: MouthPrior | None, name: str, model, tracked) -> bool:
    """Whether replacing ``tracked`` by ``model`` is not against the face's landmarks: for a
    corner, the model's must lie nearer the face's detected corner (the mid-lip points move
    with speech, where the landmarks say nothing)."""
    if prior is None or not name.startswith("corner"):
        return True
    face = prior.left if name == "corner_left" else prior.right
    return float(np.hypot(*(np.asarray(model) - face))) <= float(np.hypot(*(np.asarray(tracked) - face)))


def _distance(name: str, tracked: np.ndarray, model: np.ndarray) -> float:
    """The paper's vertical distance for the mid-lip points; both axes for the corners."""
    d = np.asarray(tracked) - np.asarray(model)
    return float(np.hypot(*d)) if name.startswith("corner") else abs(float(d[1]))


def _hypotheses(checked: list[str]) -> tuple[list[tuple[str, ...]], np.ndarray]:
    """The hypotheses "these points are wrong" over the ``checked`` points: none, each
    one, each pair but the two corners (the mouth's width would be a guess), and the
    whole inner contour (its halves fail together when the inner snake misses). Returns
    them and their incidence matrix over GROUPS."""
    names = [n for n in GROUPS if n in checked or (n == "inner" and "inner_upper" in checked)]
    hypotheses: list[tuple[str, ...]] = [()] + [(n,) for n in names]
    for i, m in enumerate(names):
        for n in names[i + 1 :]:
            if (m.startswith("corner") and n.startswith("corner")) or "inner" in (m, n):
                continue
            hypotheses.append((m, n))
    incidence = np.array([[n in h for n in GROUPS] for h in hypotheses], float)
    return hypotheses, incidence


#: How far about the mouth's box (in mouth widths, above and below) the loop reads a frame:
#: its re-runs and lip evidence reach a fraction of a width beyond the box and the model's
#: points; whole rows, as _context takes a row's median.
ROWS_READ_MARGIN = 1.5


def rows_read(image: np.ndarray, result: FrameResult) -> np.ndarray:
    """``image`` as the loop reads it for ``result``: the rows about the mouth (ROWS_READ_MARGIN),
    in a frame-sized array whose other rows are zeros the system never backs with memory (a
    frame held back, FeedbackLoop.whole_frames)."""
    # An anonymous mapping: its pages are zero until written, whatever the allocator does
    # (np.zeros may reuse freed heap and clear all of it, which costs what it would save).
    buffer = mmap.mmap(-1, max(1, image.nbytes))
    out = np.frombuffer(buffer, image.dtype, count=image.size).reshape(image.shape)
    if result.tracked and result.bbox is not None:
        x0, y0, x1, y1 = result.bbox
        margin = ROWS_READ_MARGIN * max(x1 - x0, 1.0)
        top, bottom = max(0, int(y0 - margin)), min(image.shape[0], int(math.ceil(y1 + margin)) + 1)
        out[top:bottom] = image[top:bottom]
    return out


class _LeastSquares:
    """Rows ``a x = b`` (already divided by their sigmas) solved for many row selections
    at once: the normal equations are sums of per-row outer products."""

    def __init__(self, a: np.ndarray, b: np.ndarray, n_measured: int):
        self.a, self.b, self.n_measured = a, b, n_measured
        self.outer = (a[:, :, None] * a[:, None, :]).reshape(len(a), -1)
        self.rhs = a * b[:, None]

    def _normal(self, keep: np.ndarray) -> np.ndarray:
        """The normal matrices (H, n, n) of the rows weighted by ``keep`` (H, rows)."""
        n = self.a.shape[1]
        return (keep @ self.outer).reshape(len(keep), n, n) + 1e-9 * np.eye(n)

    def solve(self, keep: np.ndarray) -> np.ndarray:
        """Solutions (H, n) for row weights ``keep`` (H, rows)."""
        return _cholesky_solve(self._normal(keep), keep @ self.rhs, False)[0]

    def solve_with_covariance(self, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Solutions (H, n) as :meth:`solve`, and their covariances (the inverse normal
        matrices), from one factorisation."""
        return _cholesky_solve(self._normal(keep), keep @ self.rhs, True)

    def misfit(self, x: np.ndarray, keep: np.ndarray, cap: float) -> np.ndarray:
        """Chi-square of each solution over its kept rows; a measured row adds at most
        ``cap``^2 (a lone snake point off its edge decides nothing)."""
        r2 = (x @ self.a.T - self.b) ** 2 * keep
        m = self.n_measured
        return np.minimum(r2[:, :m], cap**2).sum(axis=1) + r2[:, m:].sum(axis=1)


@kernel("f8[:, :, :], f8[:, :], b1")
def _cholesky_solve(normal, rhs, inverse):
    """Solutions (H, n) of the symmetric positive definite systems normal (H, n, n) x = rhs
    (H, n), by Cholesky, and with ``inverse`` the inverse matrices (H, n, n) (else an empty
    array). Compiled: numpy's batched solve spends most of its time per matrix on dispatch
    for these 8 x 8 systems (the priors keep every one definite)."""
    count, n = rhs.shape
    x = np.empty((count, n))
    inv = np.empty((count if inverse else 0, n, n))
    unit = np.zeros(n)
    for h in range(count):
        lower = small.cholesky(normal[h])
        x[h] = small.cholesky_solve(lower, rhs[h])
        if inverse:
            for c in range(n):  # column c of the inverse solves for the unit vector e_c
                unit[c] = 1.0
                inv[h, :, c] = small.cholesky_solve(lower, unit)
                unit[c] = 0.0
    return x, inv


@dataclass
class _FitRows:
    """One frame's least-squares problem for LipFeedback.fit and what its stages find."""

    rows: _LeastSquares
    n_rows: int
    groups: dict[str, np.ndarray]  # point (or "inner") -> its rows
    members: np.ndarray  # (groups, rows) the same, GROUPS order
    u0: np.ndarray  # the measured coordinates (U)
    measured: np.ndarray  # (6, 2) the tracked points, POINT_NAMES order
    x_mid: float
    point_jac: dict[str, np.ndarray]  # how each model point moves with du
    linear_points: np.ndarray  # (6, 2) the model's points at u0 ...
    linear_jac: np.ndarray  # (6, 2, 8) ... and how they move with du
    limits: dict[str, float]  # beyond this a point is bad, MNS
    reach: float  # the most a coordinate may be corrected, pixels
    tolerance: float  # the lips' order holds to this, pixels
    out: np.ndarray | None = None  # the rows left out
    distance: dict[str, float] = field(default_factory=dict)  # tracked to predicted, MNS
    spread: dict[str, float] = field(default_factory=dict)  # of each prediction, MNS
    predicted: dict[str, np.ndarray] = field(default_factory=dict)
    stopped: str = ""  # why the one-by-one search stopped short of a point beyond its limit

    def spreads(self, cov: np.ndarray) -> np.ndarray:
        """Standard deviations (H, 6) in pixels of the six model points fitted with the
        covariances ``cov`` (H, 8, 8), propagated: both axes of a corner, the ordinate of a
        mid-lip point (its linear_jac's abscissa row is zero)."""
        variance = np.einsum("pcu,huv,pcv->hp", self.linear_jac, cov, self.linear_jac)
        return np.sqrt(variance / _JAC_ROWS)

    def plausible(self, steps: np.ndarray) -> np.ndarray:
        """Per step (H, 8): lips in their order (outer upper above inner upper, and so on)
        and no coordinate moved more than the reach from what was tracked."""
        u, tol = self.u0 + steps, self.tolerance
        outer_up, inner_up = u[:, U.OUTER_UPPER], u[:, U.INNER_UPPER]
        inner_low, outer_low = u[:, U.INNER_LOWER], u[:, U.OUTER_LOWER]
        ordered = (
            (outer_up <= inner_up + tol) & (inner_up <= inner_low + tol) & (inner_low <= outer_low + tol)
        )
        return ordered & (np.abs(steps).max(axis=1) <= self.reach)


def _model_points(curves: np.ndarray, x_mid: float) -> np.ndarray:
    """The six control points (B, 6, 2), POINT_NAMES order, of model curves (B, 4, S, 2):
    the outer curves' ends and the four curves at the mouth's middle abscissa."""
    out = np.empty((len(curves), 6, 2))
    out[:, 0] = 0.5 * (curves[:, 0, 0] + curves[:, 1, 0])
    out[:, 1] = 0.5 * (curves[:, 0, -1] + curves[:, 1, -1])
    out[:, 2:, 0] = x_mid
    out[:, 2:, 1] = _interp_curves(curves, np.full((4, 1), x_mid))[:, :, 0]
    return out


def _side(value: np.ndarray) -> np.ndarray:
    """Derivative factor of max(value, 0): 1 above, 0 below, 1/2 at the switch."""
    return np.where(value > 1e-9, 1.0, np.where(value < -1e-9, 0.0, 0.5))


@kernel("f8[:, :, :], f8[:, :, :, :], f8[:, :]")
def _interp_linearised(curves, d_curves, x):
    """y of curves (K, S, 2) at abscissae x (K, Q), and its derivatives (K, Q, n) given
    the curves' (K, S, 2, n): a sample moving sideways changes y at a fixed abscissa
    by minus the slope times its motion. (Compiled: a few dozen queries, each a search
    along its curve.) NaN abscissae give NaN."""
    k_curves, samples = curves.shape[0], curves.shape[1]
    queries, n = x.shape[1], d_curves.shape[3]
    y, dy = np.empty((k_curves, queries)), np.empty((k_curves, queries, n))
    for k in range(k_curves):
        for q in range(queries):
            below = 0  # the segment: the samples at or left of the abscissa
            for i in range(samples):
                if curves[k, i, 0] <= x[k, q]:
                    below += 1
            i = min(max(below, 1), samples - 1)
            x0, x1, f0, f1 = curves[k, i - 1, 0], curves[k, i, 0], curves[k, i - 1, 1], curves[k, i, 1]
            run = 1e-9 if x1 == x0 else x1 - x0
            t = (x[k, q] - x0) / run
            slope = (f1 - f0) / run
            y[k, q] = f0 + t * (f1 - f0)
            for j in range(n):
                d_x = (1 - t) * d_curves[k, i - 1, 0, j] + t * d_curves[k, i, 0, j]
                d_y = (1 - t) * d_curves[k, i - 1, 1, j] + t * d_curves[k, i, 1, j]
                dy[k, q, j] = d_y - slope * d_x
    return y, dy


def _interp_curves(curves: np.ndarray, x: np.ndarray) -> np.ndarray:
    """y of curves (B, K, S, 2) (x increasing along S) at abscissae x (K, Q): (B, K, Q).

    np.interp for a batch of nearby curves at once: the segments are found on the first
    curve and used for all (a curve a little off extends its segment linearly). NaN
    abscissae give NaN."""
    xp, fp = curves[..., 0], curves[..., 1]
    idx = (xp[0, :, :, None] <= x[:, None, :]).sum(axis=1)
    idx = np.clip(idx, 1, xp.shape[2] - 1)
    k = np.arange(len(x))[:, None]
    x0, x1 = xp[:, k, idx - 1], xp[:, k, idx]
    f0, f1 = fp[:, k, idx - 1], fp[:, k, idx]
    t = (x - x0) / np.where(x1 == x0, 1e-9, x1 - x0)
    return f0 + t * (f1 - f0)

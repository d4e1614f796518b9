"""The forward analysis chain, one frame at a time (sections 2.1 and 2.2).

    frame -> face framing (YuNet: box, five landmarks) -> region of interest
          -> LUX (L, U) -> 3-class k-means (started from this face's lips and cheeks)
          -> M filter (Eq. 3, weighted by where the face puts the mouth) -> lip box
             (+ Lucas-Kanade links) -> outer snake -> inner snake -> six control points
          -> checked against the face's geometry (face.MouthPrior)

The face's landmarks say where the mouth is before its lips are looked for: the search region,
the first lip box and the corners' reach come from them, and a mouth they disagree with is
lost, never tracked. When the lip map holds no mouth the face agrees with, the lips are started
where the landmarks put them and the snakes find their edges.

:class:`Tracker` owns the state carried from frame to frame (face and landmarks, k-means
centres, Lucas-Kanade points, last mouth box); every stage is a function of
arrays in its own module. All analysis runs on a region of interest scaled to a
working resolution, and results are mapped back to input-frame pixels.
"""

from __future__ import annotations

import math
import threading
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import cv2
import numpy as np

from ..errors import AnalysisError
from ..names import POINT_NAMES, TRACKED
from . import face as face_framing
from .corners import CornerParams, dark_line, line_ends, refine_corners, side_skin
from .kernels import compile_kernels, kernel
from .kmeans import FACE, LIPS, KMeansParams, classify, face_centres, lip_like
from .lipbox import LipRegion, MFilterParams, extend_corners, follow_mouth, locate_mouth, m_filter
from .lux import HueSpace, LuxParams, is_colour
from .motion import GreyWindow, HeadTracker, MotionParams, halvings, rigid_shift, track_points
from .resample import halve, halvings_below, turned_region
from .small import median
from .snake import (
    Contour,
    SnakeParams,
    converge_inner,
    converge_outer,
    drop_outer_lower,
    edge_potentials,
    gradient_maps,
    initial_inner,
    initial_outer,
    lift_outer_upper,
)
from .symmetry import MirrorParams, mirror_axis

#: Control point -> the MPEG-4 feature point it is, for non-mirrored footage of a face that
#: looks at the camera (the face's left, +X, on the image's right).
FEATURE_POINTS = {
    "corner_left": "8.4",
    "corner_right": "8.3",
    "outer_upper": "8.1",
    "outer_lower": "8.2",
    "inner_upper": "2.2",
    "inner_lower": "2.3",
}

MIN_FRAME_SIDE = 64
#: The chain's stages as timed in FrameResult.timings (milliseconds); "detection" is the face
#: detector's share, apart from "framing" (it runs on a few frames only: see redetect_every).
STAGES = ("detection", "framing", "lux", "kmeans", "lipbox", "outer_snake", "inner_snake")

Box = tuple[int, int, int, int]


_OPEN_KERNEL = np.ones((3, 3), np.uint8)


@dataclass(frozen=True)
class PriorParams:
    """How the face's landmarks guide and check the chain, in face.MouthPrior's mouth
    coordinates (the detected corners at u = -0.5 and 0.5, v across the mouth in the same
    unit). Why each value: TUNING.md."""

    #: Spread (along, across) of the M filter's weighting about the lips' usual middle: a
    #: detected corner is a tenth of the mouth's width off, often more on a smile.
    spread: tuple[float, float] = (0.45, 0.22)
    #: A first sight further than this from where the landmarks put the six points (spreads,
    #: MouthPrior.deviation) is also started from the template; the nearer mouth is kept.
    accept_deviation: float = 1.5
    #: ... as is one whose corners' line turns further than this from the face's (degrees;
    #: annotated mouths: within 8.7), and of the two the one that does not is kept.
    max_turn: float = 10.0
    #: A tracked mouth further than this is looked for afresh (real mouths: beyond it in 2-5 %
    #: of frames; see TUNING.md) ...
    track_deviation: float = 2.0
    #: ... and one further than this is looked at mirrored too (TrackerParams.mirrored_looks).
    mirror_deviation: float = 1.0
    #: The mouth may end this far beyond a detected corner (detected corners' distances).
    corner_slack: float = 0.3
    #: A found corner this close to the detected one is the chain's alone; further, the two
    #: are averaged (see _fused_corner).
    corner_spread: float = 0.12
    #: A turned head shifts the lips' middle toward the nose tip's side by this share of the
    #: nose's shift (it stands out about 0.4 as far) ...
    middle_parallax: float = 0.4
    #: ... by at most this much of the mouth's width, and not for a nose shifted less than
    #: this (a frontal face's detected nose is that far off) ...
    max_middle_shift: float = 0.12
    nose_noise: float = 0.04
    #: ... averaged over the shot's last this many detections.
    middle_shift_detections: int = 8
    #: The mouth's own mirror axis (symmetry.mirror_axis) moves that middle this share of the
    #: way toward it ...
    mirror_weight: float = 0.5
    #: ... where the mouth mirrors well about it (a correlation) ...
    mirror_min_score: float = 0.7
    #: ... and it lies within this share of the mouth's width of the nose's middle (further,
    #: one of the two is misled: a beard or a shadow on one side, a lopsided smile, a turn).
    mirror_max_disagreement: float = 0.08
    #: ... for a mouth this many frame pixels wide or more (the dev corpus's are 33-190: a
    #: smaller mouth's picture has too few pixels for its lips' middle to show).
    mirror_min_width: float = 24.0
    mirror: MirrorParams = MirrorParams()
    #: Where a face's lips lie: an ellipse's centre across the mouth and its semi-axes (along,
    #: across) about the lips' usual middle, through the corners and a slack beyond.
    mouth_zone: tuple[float, float, float] = (0.12, 0.8, 0.5)
    #: The face's own pixels about its mouth (cheeks beside the corners, the chin), short of
    #: the background beside a face: the k-means classes' sample.
    face_zone: tuple[float, float, float] = (0.15, 1.0, 0.7)
    #: Lips started from the template must show: this share of its outline in the lip class,
    #: or else the dark line where they meet across this share of its width (_line_between_lips).
    template_min_lips: float = 0.05
    template_min_line: float = 0.5
    #: Where the landmarks put the mouth and what agrees with them (measured: face.MouthGeometry).
    geometry: face_framing.MouthGeometry = face_framing.MOUTH_GEOMETRY


@dataclass(frozen=True)
class TrackerParams:
    """Tuning of the chain: each value with its reason; how it was measured: TUNING.md."""

    #: The face to track (x, y, w, h in frame pixels): the detected face it overlaps most, or
    #: this box with the usual landmarks when none is found in it (face.Face.from_box); None:
    #: the largest face the detector finds.
    face: Box | None = None
    #: The region of interest is scaled so the face is this wide, in pixels (down for
    #: large faces: speed; up by at most ``max_upscale`` for small ones, so the
    #: neighbourhoods and snakes have a few pixels per lip). YuNet's box: 115 of its pixels are
    #: the 150 of the Haar cascade's box the chain was tuned with (its boxes are 0.73-0.80 as
    #: wide on the dev clips), a mouth of about 45-50 working pixels.
    working_face_width: int = 115
    max_upscale: float = 2.0
    #: Region of interest around the previous mouth box: margins as fractions of the
    #: mouth width (sideways) and of the width again (up and down).
    roi_margin_x: float = 0.3
    roi_margin_y: float = 0.3
    #: ... and at least this many working pixels.
    min_roi_margin: int = 12
    #: The face detector runs again every this many frames (0: only after a loss), at a
    #: reduced size (DetectorParams.recheck_width, about 10 ms: 0.4 ms a frame), so that the landmarks
    #: the mouth is checked against (face.MouthPrior.disagreement) do not drift with the head
    #: tracker, and a mouth box that drifted off the mouth is caught.
    redetect_every: int = 25
    #: When tracking fails, the face is detected again before the mouth is looked for afresh
    #: in the same frame, unless it was detected fewer than this many frames ago (a mouth
    #: hidden for a while does not cost a detection every frame).
    redetect_after_loss: int = 5
    #: A head rolled by more than this (degrees: the eyes' line at the shot's first detection,
    #: then as the head tracker measures it) has its mouth analysed in a region turned level
    #: with it: the snakes move vertically, so a tilted mouth would bend their curves (see
    #: resample.turned_region).
    turn_above: float = 2.0
    #: A first sight (a shot's first mouth, or one looked for afresh), and a tracked mouth the
    #: face doubts (PriorParams.mirror_deviation), are looked at mirrored too and the two
    #: mouths averaged (Tracker.track; a mirrored look itself does not).
    mirrored_looks: bool = True
    #: Teeth: brighter than lips and skin, of a hue beyond this share of the way from the
    #: skin's to Eq. 2's 255 (skin in a highlight stays nearer its own hue) ...
    teeth_hue_share: float = 0.5
    #: ... this close above the outer upper curve (rows) lie outside it: the curve is on their
    #: lower edge, and starts again this many rows above them (the upper lip).
    teeth_reach: int = 3
    upper_lip_above_teeth: float = 3.0
    #: A face whose own skin is not reddish (a cast) is balanced to this chromaticity
    #: (b, g, r), the dev photos' cheeks' median (face.skin_balance).
    skin_chromaticity: tuple[float, float, float] = face_framing.SKIN_CHROMATICITY
    lux: LuxParams = field(default_factory=LuxParams)
    detector: face_framing.DetectorParams = face_framing.DETECTOR
    motion: MotionParams = field(default_factory=MotionParams)
    prior: PriorParams = field(default_factory=PriorParams)
    corners: CornerParams = field(default_factory=CornerParams)
    kmeans: KMeansParams = field(default_factory=KMeansParams)
    m_filter: MFilterParams = field(default_factory=MFilterParams)
    snake: SnakeParams = field(default_factory=SnakeParams)


@dataclass
class Stages:
    """Intermediate results of one frame, in working pixels (for --debug pictures)."""

    #: Working pixels (x, y arrays) -> frame pixels, for a level or a turned region.
    to_frame: Callable
    image: np.ndarray
    hue: np.ndarray
    classes: np.ndarray | None = None
    m: np.ndarray | None = None
    region: LipRegion | None = None
    initial_outer: Contour | None = None
    outer: Contour | None = None
    initial_inner: Contour | None = None
    inner: Contour | None = None


@dataclass
class FrameResult:
    """What the tracker found on one frame, in input-frame pixels (x right, y down)."""

    frame: int
    time: float
    status: str  # "tracked", "corrected" (by the feedback loop) or "lost"
    reason: str | None = None
    points: dict[str, tuple[float, float]] | None = None
    outer: np.ndarray | None = None  # (2n - 2, 2) closed polygon
    inner: np.ndarray | None = None
    bbox: tuple[float, float, float, float] | None = None  # x0, y0, x1, y1
    face: Box | None = None
    #: The face's five landmarks (face.LANDMARKS, (5, 2) frame pixels) as detected and moved
    #: with the head since.
    landmarks: np.ndarray | None = None
    #: The face as the head moves it: centre x, y, width, height (pixels), roll (radians).
    face_geometry: tuple[float, float, float, float, float] | None = None
    source: str | None = None
    timings: dict[str, float] = field(default_factory=dict)  # milliseconds per stage
    stages: Stages | None = None
    #: The feedback loop's check of each control point (feedback.PointCheck), when it ran.
    feedback: list | None = None
    #: The k-means class centres of this frame (the loop's re-runs start from them) ...
    centres: np.ndarray | None = None
    #: ... in this LUX (the chain's parameters after the face's channel gains).
    hue_space: HueSpace = field(default_factory=HueSpace)
    #: The mouth geometry the landmarks were read with (the loop checks a model against it).
    mouth_geometry: face_framing.MouthGeometry = face_framing.MOUTH_GEOMETRY
    #: Where the lips' middle lies from the corners' midpoint, a fraction of the mouth's width
    #: along it (the head's turn and the mouth's mirror axis: Tracker._middle_shift), for
    #: whoever moves the corners afterwards.
    middle_shift: float = 0.0
    #: Control points the feedback loop found hidden (no lip evidence where the model puts
    #: lips: a hand, a finger, a microphone): their places are the model's, held.
    occluded: tuple[str, ...] = ()

    @property
    def tracked(self) -> bool:
        """The frame has points (as tracked, or corrected by the feedback loop)."""
        return self.status in TRACKED

    @property
    def mouth_width(self) -> float | None:
        if not self.points:
            return None
        (x0, y0), (x1, y1) = self.points["corner_left"], self.points["corner_right"]
        return float(np.hypot(x1 - x0, y1 - y0))

    def mirrored(self, width: int) -> FrameResult:
        """This result as found on the frame mirrored left to right (``width`` pixels wide),
        in the frame itself: x mirrored, the names by the image's side swapped, each contour's
        curves from the left corner again. No stages, no checks."""

        def x(v):
            return width - 1 - v

        out = replace(self, stages=None, feedback=None, middle_shift=-self.middle_shift)
        if self.points:
            swap = {"corner_left": "corner_right", "corner_right": "corner_left"}
            moved = {swap.get(n, n): (x(px), py) for n, (px, py) in self.points.items()}
            out.points = {n: moved[n] for n in POINT_NAMES if n in moved}
        for name in ("outer", "inner"):
            polygon = getattr(self, name)
            if polygon is not None:
                n = (len(polygon) + 2) // 2  # upper curve left to right, lower right to left
                flipped = np.column_stack([x(polygon[:, 0]), polygon[:, 1]])
                setattr(out, name, np.concatenate([flipped[:n][::-1], flipped[n:][::-1]]))
        if self.bbox is not None:
            x0, y0, x1, y1 = self.bbox
            out.bbox = (x(x1), y0, x(x0), y1)
        if self.face is not None:
            out.face = face_framing.mirrored_box(self.face, width)
        if self.landmarks is not None:
            out.landmarks = face_framing.mirrored_landmarks(self.landmarks, width)
        if self.face_geometry is not None:
            out.face_geometry = _mirrored_geometry(self.face_geometry, width)
        return out

    def to_json(self) -> dict:
        """The frame's entry in the ``liptrack.track/1`` layout."""
        out: dict = {"frame": self.frame, "time": round(self.time, 6), "status": self.status}
        if self.source is not None:
            out["source"] = self.source
        if self.face is not None:
            out["face"] = [int(v) for v in self.face]
        if self.face_geometry is not None:
            out["head"] = [round(float(v), 4) for v in self.face_geometry]
        if self.landmarks is not None:
            out["landmarks"] = face_framing.landmarks_json(self.landmarks)
        if not self.tracked:
            out["reason"] = self.reason
            return out

        def r(values) -> list:  # to a hundredth of a pixel, all at once (round() per value
            return np.round(np.asarray(values, float), 2).tolist()  # was a third of a write)

        out["points"] = dict(zip(self.points, r(list(self.points.values())), strict=True))
        out["outer"] = r(self.outer)
        out["inner"] = r(self.inner)
        out["bbox"] = r(self.bbox)
        if self.occluded:
            out["occluded"] = list(self.occluded)
        if self.feedback is not None:
            out["feedback"] = [c.to_json() for c in self.feedback]
        return out

    @classmethod
    def from_json(cls, entry: dict) -> FrameResult:
        """A track file's frame (``liptrack.track/1``, checked by trackfile.read_track; also
        the reference landmarker's, which has points only) as a frame result: the points, the
        face and the head's geometry, the contours and box where given, the occluded points.
        (The loop's per-point checks stay in the file: they are a report.)"""
        result = cls(int(entry["frame"]), float(entry.get("time", 0.0)), entry["status"], entry.get("reason"))
        result.source = entry.get("source")
        if entry.get("face"):
            result.face = tuple(entry["face"])
        if entry.get("head"):
            result.face_geometry = tuple(float(v) for v in entry["head"])
        if entry.get("landmarks"):
            result.landmarks = np.array([entry["landmarks"][name] for name in face_framing.LANDMARKS], float)
        if result.tracked:
            result.points = {name: tuple(xy) for name, xy in entry["points"].items()}
            if entry.get("outer") is not None:
                result.outer, result.inner = np.array(entry["outer"], float), np.array(entry["inner"], float)
            if entry.get("bbox") is not None:
                result.bbox = tuple(entry["bbox"])
            result.occluded = tuple(entry.get("occluded") or ())
        return result


class _StageClock:
    """Times the chain's stages into a frame's timings (milliseconds; a frame analysed more
    than once adds up): each lap is the time since the last, the face detector's share apart
    (it is its own stage, "detection")."""

    def __init__(self, timings: dict):
        self.timings = timings
        self.start = _time.perf_counter()
        self.detection = timings.get("detection", 0.0)  # at the last lap

    def lap(self, stage: str) -> None:
        now, detection = _time.perf_counter(), self.timings.get("detection", 0.0)
        spent = (now - self.start) * 1e3 - (detection - self.detection)
        self.timings[stage] = self.timings.get(stage, 0.0) + spent
        self.start, self.detection = now, detection


@dataclass
class _Work:
    """One frame's working region (level with the head, at the working scale) and what the
    stages find in it, in working pixels."""

    prior: face_framing.MouthPrior
    image: np.ndarray
    to_frame: Callable
    to_work: Callable
    sx: float  # working pixels per frame pixel
    link_box: Box | None  # the last mouth box, for following the lip components
    stages: Stages | None = None  # the pictures, in debug mode
    luminance: np.ndarray | None = None
    hue: np.ndarray | None = None
    grid: tuple | None = None  # mouth coordinates of the working pixels (first sight)
    classes: np.ndarray | None = None
    lip: np.ndarray | None = None
    template: Contour | None = None  # the face's template, when started from the prior
    region: LipRegion | None = None
    detected: tuple | None = None  # the detected corners
    reach: tuple[int, int] | None = None  # the columns the mouth's ends stay within
    outer0: Contour | None = None
    outer: Contour | None = None
    maps: np.ndarray | None = None  # the snakes' edge potentials
    centre_y: float = 0.0
    skin_hue: float = 0.0
    middle: object = None  # the outer contour's middle third (_middle_third)
    inner: Contour | None = None


@dataclass
class _FollowedFace:
    """The face followed through a shot: detected now and then, moved with the head's own
    motion in between (see Tracker._follow_head)."""

    #: Its box and landmarks as detected and moved since; its mouth prior (face.MouthPrior)
    #: says where the mouth may be.
    detected: face_framing.Face | None = None
    #: Centre x, y, width, height (frame px) and roll (radians), as the head moves them.
    geometry: tuple[float, float, float, float, float] | None = None
    head: HeadTracker = field(default_factory=HeadTracker)
    detected_on: int = 0  # the frame of the last detection
    head_frame: int = -1  # the frame the head was last followed on (once a frame)
    scale: float | None = None  # working pixels per frame pixel
    #: The lips' middle from the corners' midpoint (see middle_shift): the last detections'
    #: and their mean.
    shifts: list[float] = field(default_factory=list)
    middle_shift: float = 0.0
    #: Channel gains for a face whose skin is not reddish (a colour cast: face.skin_balance).
    balance: np.ndarray | None = None

    def mirrored(self, width: int, frame_count: int) -> _FollowedFace:
        """This face on the frame mirrored left to right (``width`` pixels wide), for a look at
        that frame only (the tracker's ``frame_count`` after it): detected and followed there
        already, its head features left behind (a look of one frame has no motion to follow)."""
        out = replace(self, head=HeadTracker(self.head.params), shifts=[-v for v in self.shifts])
        out.middle_shift = -self.middle_shift
        out.detected_on = out.head_frame = frame_count
        if self.detected is not None:
            out.detected = self.detected.mirrored(width)
        if self.geometry is not None:
            out.geometry = _mirrored_geometry(self.geometry, width)
        return out


def _mirrored_geometry(geometry: tuple, width: int) -> tuple:
    """A head's centre x, y, width, height and roll (frame px, radians) as on the frame
    mirrored left to right (``width`` pixels wide)."""
    cx, cy, w, h, roll = geometry
    return (width - 1 - cx, cy, w, h, -roll)


@dataclass
class _LastMouth:
    """What the last mouth found leaves for the next frame; losing the mouth is a fresh one."""

    box: tuple[float, float, float, float] | None = None  # frame px
    #: Its width and height along and across its level (frame px), for a turned region.
    size: tuple[float, float] | None = None
    centres: np.ndarray | None = None  # the k-means classes' centres
    #: Points for Lucas-Kanade (frame px), which of them join lip components (not the
    #: corners), and the grey window around the mouth both frames are cropped to.
    lk_points: np.ndarray | None = None
    lk_joins: np.ndarray | None = None
    grey: GreyWindow | None = None
    #: The face was looked for since the mouth was lost (a first sight starts with a detection)
    #: and since the head last moved faster than its features could follow; False: this
    #: frame's framing detects it.
    face_searched: bool = False


class Tracker:
    """Lip tracker fed one BGR uint8 frame at a time.

    >>> tracker = Tracker()
    >>> result = tracker.track(frame)          # doctest: +SKIP
    >>> result.points["corner_left"]            # doctest: +SKIP
    """

    def __init__(self, params: TrackerParams | None = None, debug: bool = False, fps: float = 25.0):
        self.params = params or TrackerParams()
        self.debug = debug
        self.fps = fps
        self.reset()

    def reset(self) -> None:
        """Forget everything carried between frames (a new shot, an unrelated still)."""
        self._face = _FollowedFace(head=HeadTracker(self.params.motion))
        self._mouth = _LastMouth()
        self._shape: tuple[int, int] | None = None
        self._count = 0

    # -- per frame --------------------------------------------------------------------

    def track_still(
        self, bgr: np.ndarray, frame: int | None = None, time: float | None = None, source: str | None = None
    ) -> FrameResult:
        """Analyse a photo: nothing carried from other pictures, and looked at twice, as it is
        and mirrored left to right (the mirrored look searches near the face found), the two
        mouths averaged, each weighed by how likely the face makes it; where only one look
        finds the mouth, that one. The detector and the chain each lean a little to one side of
        a picture, and which faces that suits is chance: the dev photos mirrored gave the chain
        alone a median of 7.0 % against 6.1 % (TUNING.md). A photo costs a second chain run and
        a detection near the face, tens of milliseconds."""
        self.reset()
        result = self._track(bgr, frame, time, source, look_mirrored=False)
        if not isinstance(bgr, np.ndarray) or bgr.ndim != 3:
            return result
        # The face found here, mirrored, is where the mirrored look searches (near it only).
        face = result.face if result.face is not None else self.params.face
        return self.with_look_of(self.mirrored(bgr.shape[1], face), bgr, result, frame, time, source)

    def mirrored(self, width: int, face: Box | None = None) -> Tracker:
        """A tracker of these parameters for the frames mirrored left to right (``width``
        pixels wide): its face, where it searches, is ``face`` (this tracker's box by default)
        mirrored."""
        face = self.params.face if face is None else face
        if face is not None:
            face = face_framing.mirrored_box(face, width)
        return Tracker(replace(self.params, face=face, mirrored_looks=False), fps=self.fps)

    def with_look_of(
        self, mirror: Tracker, bgr: np.ndarray, result: FrameResult, frame, time, source=None
    ) -> FrameResult:
        """``result`` (this tracker's look at ``bgr``) with ``mirror``'s look at the frame
        mirrored (a tracker from ``mirrored``), as one (with_mirrored_look)."""
        seen = mirror.track(cv2.flip(bgr, 1), frame, time, source)
        return self.with_mirrored_look(result, seen.mirrored(bgr.shape[1]))

    def _doubted_look(self, bgr: np.ndarray, result: FrameResult, frame, time, source) -> FrameResult:
        """``result``, a tracked mouth the face doubts, with a look at the frame mirrored by a
        tracker that starts from this tracker's face as followed, mirrored (a detection costs
        more than the look), once and not zoomed again on what it found (a look at one frame:
        the same figures at half the cost, TUNING.md); the two mouths averaged alike, as the
        face is what is in doubt."""
        width = bgr.shape[1]
        mirror = self.mirrored(width)
        mirror._face = self._face.mirrored(width, self._count)
        mirror._mouth.face_searched = True
        # A fresh tracker for this frame, which this one found in colour (tested on the shot's
        # first): no second test of the whole frame. (Not for a mirror kept across frames, as
        # --both-ways keeps one: its own shape is how it knows a new shot.)
        mirror._shape = self._shape
        seen = mirror._track(cv2.flip(bgr, 1), frame, time, source, look_mirrored=False, zoomed=False)
        return self.with_mirrored_look(result, seen.mirrored(width), weighed=False)

    def with_mirrored_look(self, result: FrameResult, seen: FrameResult, weighed: bool = True) -> FrameResult:
        """``result`` (this tracker's look at a frame) and ``seen`` (another tracker's look at
        the frame mirrored, mirrored back: FrameResult.mirrored) as one: the two mouths
        averaged, each weighed by how likely this face makes it (_blend_looks; halves when not
        ``weighed``); where only one look found the mouth, that one. ``result`` is changed in
        place, or ``seen`` returned."""
        if not seen.tracked:
            return result
        if not result.tracked:
            seen.timings, seen.stages = result.timings, result.stages
            return seen
        self._blend_looks(result, seen, weighed)
        for stage, ms in seen.timings.items():
            result.timings[f"mirrored {stage}"] = ms
        return result

    def _blend_looks(self, result: FrameResult, other: FrameResult, weighed: bool = True) -> None:
        """``result``'s mouth averaged with ``other``'s (another look at the same frame), each
        weighed by how likely this face makes it: its deviation from where the landmarks put
        the lips, in spreads, as a normal's (two mouths the face agrees with are averaged, one
        far from it gives way to the nearer); halves without the face's landmarks or when not
        ``weighed``."""
        k = 0.5
        if weighed and self._prior is not None:
            d = np.array([self._prior.deviation(result.points), self._prior.deviation(other.points)])
            w = np.exp(-0.5 * (d**2 - d.min() ** 2))
            k = float(w[1] / w.sum())  # the other look's share

        def blend(a, b):
            return (1.0 - k) * np.asarray(a, float) + k * np.asarray(b, float)

        result.points = {n: tuple(blend(result.points[n], other.points[n]).tolist()) for n in POINT_NAMES}
        for name in ("outer", "inner"):  # the contours where both have as many points
            mine, theirs = getattr(result, name), getattr(other, name)
            if mine is not None and theirs is not None and mine.shape == theirs.shape:
                setattr(result, name, blend(mine, theirs))
        result.bbox = tuple(blend(result.bbox, other.bbox).tolist())
        result.middle_shift = float(blend(result.middle_shift, other.middle_shift))

    def track(
        self, bgr: np.ndarray, frame: int | None = None, time: float | None = None, source: str | None = None
    ) -> FrameResult:
        """Analyse one frame. Never raises on bad content: a frame it cannot read is lost.

        A first sight (a shot's first mouth, or one looked for afresh) is also looked at
        mirrored left to right, by a tracker that searches near the face found, and the two
        mouths averaged as a photo's are (with_mirrored_look): the frames after it are tracked
        from it, and the detector and the chain each lean a little to one side of a picture.
        Tens of milliseconds a first sight. So is a tracked mouth further from where the face's
        landmarks put it than PriorParams.mirror_deviation, by a tracker that starts from the
        face as followed (no detection: a few milliseconds)."""
        return self._track(bgr, frame, time, source, self.params.mirrored_looks)

    def _track(self, bgr, frame, time, source, look_mirrored: bool, zoomed: bool = True) -> FrameResult:
        index = self._count if frame is None else int(frame)
        self._count = index + 1
        t = index / self.fps if time is None else float(time)
        result = FrameResult(frame=index, time=t, status="lost", source=source)
        problem = self._check_frame(bgr)
        if problem:
            result.reason = problem
            self._lose()
            return result
        if self._shape is not None and self._shape != bgr.shape[:2]:
            self.reset()
        if self._shape is None and not is_colour(bgr):
            # Checked on the first frame of a shot only: the test costs as much as a stage.
            result.reason = "frame is greyscale (LUX needs colour)"
            return result
        self._shape = bgr.shape[:2]
        try:
            acquiring = self._mouth.box is None
            self._analyse(bgr, result)
            if not acquiring and not result.tracked:
                # Tracking failed: look for the mouth afresh in the face region, in this
                # same frame, before calling it lost.
                self._lose()
                # The face is looked for again when its last detection is not recent: the mouth
                # may have been lost because the face moved off the landmarks followed since.
                recent = self._count - self._face.detected_on < self.params.redetect_after_loss
                self._mouth.face_searched = recent
                result = FrameResult(
                    frame=index, time=t, status="lost", source=source, timings=result.timings
                )
                acquiring = True
                self._analyse(bgr, result)
            from_prior = False
            doubtful = acquiring and result.tracked and self._doubtful(result)
            if acquiring and self._face.detected is not None and (doubtful or not result.tracked):
                # No mouth in the lip map that the face agrees with, or one far from where the
                # face puts it or turned from its line (a corner slid down a fold): the lips
                # started there too, their edges found by the snakes, and the mouth that
                # agrees better with the face is kept.
                first, kept = result, self._mouth
                self._lose()
                self._mouth.face_searched = True
                result = FrameResult(frame=index, time=t, status="lost", source=source, timings=first.timings)
                self._analyse(bgr, result, from_prior=True)
                from_prior = result.tracked
                if first.tracked and (not result.tracked or self._agrees_better(first, result)):
                    result, from_prior = first, False
                    self._mouth = kept
                elif not result.tracked:
                    result.reason = first.reason
            if acquiring and result.tracked:
                if zoomed:
                    result = self._zoomed_look(bgr, result, from_prior)
                if look_mirrored:
                    mirror = self.mirrored(bgr.shape[1], result.face)
                    result = self.with_look_of(mirror, bgr, result, index, t, source)
            elif look_mirrored and result.tracked and self._doubted(result):
                result = self._doubted_look(bgr, result, index, t, source)
        except (cv2.error, AnalysisError, FloatingPointError, np.linalg.LinAlgError) as exc:
            result.status, result.reason = "lost", f"analysis failed: {exc}"
        if not result.tracked:
            self._lose()
        return result

    def _zoomed_look(self, bgr: np.ndarray, first: FrameResult, from_prior: bool) -> FrameResult:
        """A first sight (``first``, found in the whole face region) analysed again zoomed on
        the box just found, as when tracking, and the two looks as one."""
        result = FrameResult(
            frame=first.frame, time=first.time, status="lost", source=first.source, timings=first.timings
        )
        self._analyse(bgr, result, relock=True, from_prior=from_prior)
        if not result.tracked:
            self._mouth.box = first.bbox
            return first
        if self._strayed(result, first):
            # The zoomed look ran off the mouth (up toward the nose, down a fold of the chin):
            # the frame keeps the first look. The next frame starts from the zoomed one, and
            # its check against the face looks afresh if it is off.
            return first
        # Zoomed or not, the chain lands a pixel or two either way of the lips' edges: the
        # two looks averaged as a photo's two ways are (TUNING.md).
        self._blend_looks(result, first)
        return result

    def _doubted(self, result: FrameResult) -> bool:
        """Whether a tracked mouth lies further from where the face's landmarks put it than
        PriorParams.mirror_deviation."""
        return self._prior.deviation(result.points) > self.params.prior.mirror_deviation

    def _doubtful(self, result: FrameResult) -> bool:
        """Whether a first sight's mouth is far from where the face's landmarks put it, or its
        corners' line turned from the face's (PriorParams.accept_deviation, max_turn)."""
        p = self.params.prior
        return self._prior.deviation(result.points) > p.accept_deviation or self._turned(result)

    def _turned(self, result: FrameResult) -> bool:
        return self._prior.turn(result.points) > self.params.prior.max_turn

    def _agrees_better(self, found: FrameResult, started: FrameResult) -> bool:
        """Whether the lip map's mouth agrees with the face at least as well as the one started
        from the template: the one not turned from the face's line, else the nearer."""
        found_turned = self._turned(found)
        if found_turned != self._turned(started):
            return not found_turned
        return self._prior.deviation(found.points) <= self._prior.deviation(started.points)

    def _strayed(self, zoomed: FrameResult, first: FrameResult) -> bool:
        """Whether the zoomed look at a first sight lies further from where the face's landmarks
        put the mouth than a tracked mouth may (PriorParams.track_deviation), and further
        than the first look."""
        far = self._prior.deviation(zoomed.points)
        return far > self.params.prior.track_deviation and far > self._prior.deviation(first.points)

    @staticmethod
    def _check_frame(bgr) -> str | None:
        if not isinstance(bgr, np.ndarray):
            return f"frame is a {type(bgr).__name__}, not an image array"
        if bgr.dtype != np.uint8:
            return f"frame is {bgr.dtype}; the tracker takes 8-bit BGR (uint8, 0-255)"
        if bgr.ndim == 2 or (bgr.ndim == 3 and bgr.shape[2] == 1):
            return "frame is greyscale (LUX needs colour)"
        if bgr.ndim == 3 and bgr.shape[2] == 4:
            return "frame has 4 channels; the tracker takes 3-channel BGR (without alpha: frame[..., :3])"
        if bgr.ndim != 3 or bgr.shape[2] != 3:
            return f"frame has shape {bgr.shape}; the tracker takes (height, width, 3) BGR"
        if min(bgr.shape[:2]) < MIN_FRAME_SIDE:
            return f"frame is smaller than {MIN_FRAME_SIDE} pixels"
        return None

    def _lose(self) -> None:
        self._mouth = _LastMouth()

    def _detect(self, bgr: np.ndarray) -> face_framing.Face | None:
        """The face to track in this frame: near the one followed so far (a speaker is never
        swapped for another face), else near the box the user gave (``face``), else the
        largest in the frame; with a user's box and no face found in it, that box with the
        landmarks where they usually lie in a face box."""
        d = self.params.detector
        if self._face.detected is not None:
            # While a mouth is tracked the re-checks only confirm the face: a coarser search.
            width = d.recheck_width if self._mouth.box is not None else d.fine_width
            return face_framing.detect_face(bgr, self._face.detected, width, d)
        if self.params.face is not None:
            given = face_framing.Face.from_box(self.params.face, d)
            return face_framing.detect_face(bgr, given, params=d) or given
        return face_framing.detect_face(bgr, params=d)

    def _place_face(self, bgr: np.ndarray, found: face_framing.Face | None) -> None:
        """A fresh detection. Its landmarks replace the followed ones (the head tracker's
        similarity drifts); the head's pose is started again from it only when nothing is
        followed or the followed face has drifted off it (detections jitter by a few pixels and
        per cent of size, which would show as head motion); the head's features are renewed."""
        if found is not None:
            tracked = self._face.detected
            if (
                tracked is None
                or self._face.geometry is None
                or face_framing.overlap(tracked.box, found.box) < 0.5
            ):
                x, y, w, h = found.box
                self._face.geometry = (x + w / 2, y + h / 2, float(w), float(h), found.roll)
            if tracked is None:
                # Once a face: gains changed mid-shot would move every class's hue.
                self._face.balance = face_framing.skin_balance(bgr, found, self.params.skin_chromaticity)
            self._face.detected = found
            # Measured on the detections themselves (the landmarks moved by the head tracker
            # keep the nose where the head's similarity puts it, which a turn does not move),
            # averaged over the shot's: one detection's nose is off by a few per cent.
            self._face.shifts.append(middle_shift(found, self.params.prior))
            self._face.middle_shift = float(
                np.mean(self._face.shifts[-self.params.prior.middle_shift_detections :])
            )
        if self._face.geometry is not None:
            self._seed_head(bgr)

    def _seed_head(self, bgr: np.ndarray) -> None:
        """Pick the head's features in the face box where the head has moved it."""
        cx, cy, w, h, _ = self._face.geometry
        self._face.head.seed(bgr, (cx - w / 2, cy - h / 2, w, h))

    def _follow_head(self, bgr: np.ndarray) -> None:
        """Move the face box and its landmarks with the head's own motion (see
        motion.HeadTracker)."""
        if self._face.geometry is None:
            return
        followed = self._face.head.points is not None
        matrix = self._face.head.update(bgr)
        if matrix is None:
            if followed:
                # The head moved faster than its features could follow (or beyond a
                # similarity): its box and landmarks are where the last frame had them, so the
                # face is looked for where it is now, this frame (_framing).
                self._mouth.face_searched = False
            self._seed_head(bgr)
            return
        cx, cy, w, h, roll = self._face.geometry
        # A similarity [[a, -b, tx], [b, a, ty]]: scale sqrt(a^2 + b^2), rotation atan2(b, a).
        (a, nb, tx), (b, a2, ty) = matrix.tolist()
        scale = math.sqrt(abs(a * a2 - nb * b))
        roll += math.atan2(b, a)
        self._face.geometry = (a * cx + nb * cy + tx, b * cx + a2 * cy + ty, w * scale, h * scale, roll)
        if self._face.detected is not None:
            self._face.detected = self._face.detected.moved(matrix)
        if self._face.head.running_out():
            # New features on this frame, whose motion is already measured: waiting until
            # none is left would lose the next frame's, and the head pose would drift.
            self._seed_head(bgr)

    def _lk_window(self, shape) -> Box | None:
        """The window Lucas-Kanade works in: the last mouth box with a mouth width around it."""
        if self._mouth.box is None:
            return None
        x0, y0, x1, y1 = self._mouth.box
        bw = x1 - x0 + 1
        box = (int(x0 - bw), int(y0 - bw), int(3 * bw), int(y1 - y0 + 1 + 2 * bw))
        return face_framing.clip_box(box, shape)

    def _roi_margins(self, mouth_width: float, scale: float) -> tuple[float, float]:
        """The region of interest's margins beside and above/below the mouth (frame px), level
        or turned: fractions of the mouth's width, and at least ``min_roi_margin`` working pixels
        (a small mouth still needs some skin around it for the hue histogram)."""
        p = self.params
        least = p.min_roi_margin / scale
        return max(least, p.roi_margin_x * mouth_width), max(least, p.roi_margin_y * mouth_width)

    def _turned_mouth_region(self, bgr: np.ndarray, scale: float, tilt: float):
        """The turned region around the last mouth (its margins those of the level region,
        _roi_margins, along and across the mouth; its centre the last box's, moved by
        Lucas-Kanade), and the link box: the last mouth's own extent about the region's
        centre, where the last mouth box is."""
        x0, y0, x1, y1 = self._mouth.box
        bw, bh = self._mouth.size
        mx, my = self._roi_margins(bw, scale)
        image, to_frame, to_work = turned_region(
            bgr, scale, tilt, (0.5 * (x0 + x1), 0.5 * (y0 + y1)), (bw + 2 * mx, bh + 2 * my)
        )
        cu, cv = 0.5 * (image.shape[1] - 1), 0.5 * (image.shape[0] - 1)
        hw, hh = 0.5 * (bw * scale - 1), 0.5 * (bh * scale - 1)
        link_box = (int(cu - hw), int(cv - hh), int(np.ceil(cu + hw)), int(np.ceil(cv + hh)))
        return image, to_frame, to_work, link_box

    @property
    def _prior(self) -> face_framing.MouthPrior | None:
        face = self._face.detected
        return None if face is None else face_framing.MouthPrior.of(face, self.params.prior.geometry)

    def _framing(self, bgr: np.ndarray, timings: dict) -> tuple[Box, float] | None:
        """Region of interest (frame pixels) and working scale for this frame; None when no
        face is found (no mouth is looked for outside a face)."""
        h, w = bgr.shape[:2]
        every = self.params.redetect_every
        due = every and self._count - self._face.detected_on >= every
        if self._face.detected is None or not self._mouth.face_searched or due:
            start = _time.perf_counter()
            found = self._detect(bgr)
            if found is None and self._mouth.box is None and self._face.detected is not None:
                # The followed face is gone (its mouth lost, nothing near it): any face now.
                self._face.detected = None
                found = self._detect(bgr)
            timings["detection"] = timings.get("detection", 0.0) + (_time.perf_counter() - start) * 1e3
            self._place_face(bgr, found)
            self._mouth.face_searched = True
            self._face.detected_on = self._count
        if self._face.detected is None:
            return None
        face_w = self._face.detected.box[2]
        if self._face.scale is None or self._mouth.box is None:
            scale = min(self.params.max_upscale, self.params.working_face_width / float(face_w))
            # Near 1, resampling costs time and blurs the lips for nothing.
            self._face.scale = 1.0 if 0.75 <= scale <= 1.33 else scale
        if self._mouth.box is not None:
            x0, y0, x1, y1 = self._mouth.box
            bw = x1 - x0 + 1
            mx, my = self._roi_margins(bw, self._face.scale)
            roi = (round(x0 - mx), round(y0 - my), round(bw + 2 * mx), round(y1 - y0 + 1 + 2 * my))
        else:
            roi = self._prior.search_box(bgr.shape)
        clipped = face_framing.clip_box(roi, bgr.shape)
        return (clipped or (0, 0, w, h)), self._face.scale

    def _analyse(
        self, bgr: np.ndarray, result: FrameResult, relock: bool = False, from_prior: bool = False
    ) -> None:
        """The chain on one frame, into ``result``, as named stages, each timed (STAGES).
        ``relock``: analyse again, zoomed on the box just found (no Lucas-Kanade step).
        ``from_prior``: the lips are not looked for in the lip map but started where the
        face's landmarks put them (face.MouthPrior.template), the snakes finding their edges.
        A stage that finds no mouth gives ``result`` its reason, and the analysis ends there."""
        clock = _StageClock(result.timings)
        links = None if relock else self._follow(bgr)
        work = self._work_region(bgr, result)
        clock.lap("framing")
        if work is None:
            result.reason = "no face found"
            return
        self._lux(work)
        clock.lap("lux")
        result.stages = work.stages
        # First sight (no Lucas-Kanade links): the M filter, weighted by the face's prior.
        locating = links is None or len(links) < 3
        self._classes(work, locating)
        clock.lap("kmeans")
        problem = self._locate(work, links, locating, from_prior)
        clock.lap("lipbox")
        if problem:
            result.reason = problem
            return
        self._outer_contour(work, locating)
        clock.lap("outer_snake")
        self._inner_contour(work)
        clock.lap("inner_snake")
        tracking = not relock and not from_prior and self._mouth.box is not None
        problem = self._control_points(work, result, tracking)
        if problem:
            result.reason = problem
            return
        self._remember(bgr, work, result)

    def _follow(self, bgr: np.ndarray) -> np.ndarray | None:
        """Lucas-Kanade: the last mouth box moved with the lips, before framing; the followed
        points that join lip components (None without a last mouth). Both frames are cropped
        to the window saved with the last mouth: pyramids of the whole frame would cost more
        than the rest of the chain."""
        if self._mouth.box is None or self._mouth.lk_points is None or self._mouth.grey is None:
            return None
        grey = self._mouth.grey
        new, ok = track_points(grey, grey.same_frame(bgr), self._mouth.lk_points, params=self.params.motion)
        shift = rigid_shift(self._mouth.lk_points, new, ok)
        x0, y0, x1, y1 = self._mouth.box
        self._mouth.box = (x0 + shift[0], y0 + shift[1], x1 + shift[0], y1 + shift[1])
        return new[ok & self._mouth.lk_joins]

    def _work_region(self, bgr: np.ndarray, result: FrameResult) -> _Work | None:
        """The face framed (detected now and then, followed in between) and the region the
        mouth is analysed in, level with the head, at the working scale; None without a face."""
        if self._face.head_frame != self._count:
            # Once a frame: a frame analysed again (a first sight zoomed, a retry) has no motion.
            self._follow_head(bgr)
            self._face.head_frame = self._count
        framing = self._framing(bgr, result.timings)
        if framing is None:
            return None
        roi, scale = framing
        prior = self._prior
        result.face = self._face.detected.int_box
        result.landmarks = self._face.detected.landmarks.copy()
        result.mouth_geometry = self.params.prior.geometry
        if self._face.geometry is not None:
            cx, cy, w, h, roll = self._face.geometry
            result.face_geometry = (cx, cy, w, h, roll)
        # The mouth's tilt: the head's roll (the lips' own corners are far noisier, and a
        # region turned by their tilt would feed its errors back into the next tilt); at first
        # sight the landmarks' (see MouthPrior.tilt).
        turned = math.radians(self.params.turn_above)
        tilt = self._face.geometry[4] if self._face.geometry is not None else 0.0
        link_box = None
        if self._mouth.box is not None and self._mouth.size is not None and abs(tilt) > turned:
            image, to_frame, to_work, link_box = self._turned_mouth_region(bgr, scale, tilt)
            sx = scale
        elif self._mouth.box is None and abs(prior.tilt) > turned:
            centre, extent = prior.search_centre_and_size()
            image, to_frame, to_work = turned_region(bgr, scale, prior.tilt, centre, extent)
            sx = scale
        else:
            rx, ry, rw, rh = roi
            # Halved first when reduced more than twice (OpenCV's area resampling costs ten
            # times as much as its 2 x 2 means); the region is then what the halvings cover.
            times = halvings_below(scale)
            while times and min(rw, rh) >> times < 8:
                times -= 1
            image = halve(bgr[ry : ry + rh, rx : rx + rw], times)
            rw, rh = (rw >> times) << times, (rh >> times) << times
            size = (max(8, round(rw * scale)), max(8, round(rh * scale)))
            if scale != 1.0 and size != image.shape[1::-1]:
                resampling = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
                image = cv2.resize(image, size, interpolation=resampling)
            sx, sy = image.shape[1] / rw, image.shape[0] / rh

            def to_frame(x, y):
                return (np.asarray(x) + 0.5) / sx - 0.5 + rx, (np.asarray(y) + 0.5) / sy - 0.5 + ry

            def to_work(x, y):
                return (np.asarray(x) - rx + 0.5) * sx - 0.5, (np.asarray(y) - ry + 0.5) * sy - 0.5

            if self._mouth.box is not None:
                bx0, by0 = to_work(self._mouth.box[0], self._mouth.box[1])
                bx1, by1 = to_work(self._mouth.box[2], self._mouth.box[3])
                link_box = (int(bx0), int(by0), int(np.ceil(bx1)), int(np.ceil(by1)))
        return _Work(prior, image, to_frame, to_work, sx, link_box)

    def _hue_space(self) -> HueSpace:
        """The LUX the followed face is seen in: the chain's, after its colour balance."""
        return HueSpace(self.params.lux, self._face.balance)

    def _lux(self, work: _Work) -> None:
        """L and U of the working region (Eq. 1, 2)."""
        work.luminance, work.hue, _lam = self._hue_space().lux(work.image)
        if self.debug:
            work.stages = Stages(to_frame=work.to_frame, image=work.image, hue=work.hue)

    def _classes(self, work: _Work, locating: bool) -> None:
        """The 3-class k-means (the previous frame's centres, or this face's own lips and skin
        at first sight) and the lip map, opened."""
        p = self.params
        if self._mouth.centres is None or locating:
            work.grid = _mouth_grid(work.prior, work.to_frame, work.hue.shape)
        centres = self._mouth.centres
        if centres is None:
            # First sight: the classes start from this face's own lips and skin.
            centres = face_centres(work.hue, work.grid, p.kmeans)
        sample = _inside(work.grid, p.prior.face_zone) if work.grid is not None else None
        work.classes, self._mouth.centres = classify(work.hue, centres, p.kmeans, sample)
        # An opening removes speckle and the thin bridges (philtrum, nasolabial
        # shadows) that would join the mouth to other reddish areas.
        lips = (work.classes == LIPS).view(np.uint8)
        work.lip = cv2.morphologyEx(lips, cv2.MORPH_OPEN, _OPEN_KERNEL) > 0

    def _locate(self, work: _Work, links, locating: bool, from_prior: bool) -> str | None:
        """The lip region: found by the M filter at first sight, followed with the Lucas-Kanade
        points afterwards (the paper's discussion: "non linear filter for BB initial
        localisation, motion estimation via LK algorithm for BB tracking"), or the face's
        template; its ends within reach of the detected corners. Why there is none, if so."""
        p, prior, lip, hue = self.params, work.prior, work.lip, work.hue
        m = None
        if from_prior:
            work.template = _template_contour(prior, work.to_work, p.snake.points_per_lip)
            region = _template_region(work.template, lip, p.prior, work.luminance, work.classes)
        elif not locating:
            lx, ly = work.to_work(links[:, 0], links[:, 1])
            region = follow_mouth(lip, np.stack([lx, ly], axis=1), work.link_box)
        else:
            m = m_filter(lip, p.m_filter)
            region = locate_mouth(
                lip,
                m,
                _prior_weight(prior, work.grid, p.prior.spread),
                _inside(work.grid, p.prior.mouth_zone),
                params=p.m_filter,
            )
        if region is not None and work.template is None:
            centres, classes = self._mouth.centres, work.classes

            def like(window):
                return lip_like(hue, classes, centres, p.kmeans, window)

            region = extend_corners(region, like, p.m_filter.corner_reach)
        # The mouth's ends stay within reach of the face's detected corners (a fold of the
        # cheek or the chin joined to the lips is cut there).
        (dlx, drx), (dly, dry) = work.to_work(
            np.array([prior.left[0], prior.right[0]]), np.array([prior.left[1], prior.right[1]])
        )
        work.detected = ((float(dlx), float(dly)), (float(drx), float(dry)))  # working pixels
        work.reach = _corner_reach(work.detected, p.prior.corner_slack * prior.width * work.sx, hue.shape[1])
        if region is not None:
            region = region.within_columns(*work.reach)
        work.region = region
        if work.stages:
            work.stages.classes, work.stages.m, work.stages.region = work.classes, m, region
        if region is None:
            return "no lip region in the search area"
        return self._implausible(region, lip, work.sx, prior)

    def _outer_contour(self, work: _Work, locating: bool) -> None:
        """The corners and the outer snake from the lip box and the lip map; lifted above the
        teeth where they show."""
        p, region, luminance, hue = self.params, work.region, work.luminance, work.hue
        left, right, top, bottom, x_start = _corners_and_profiles(region.mask, region.box)
        skin = side_skin(luminance, work.classes == FACE, region.box)
        template = work.template
        ends = line_ends(luminance, region.box, skin, work.reach, p.corners) if template is not None else None
        if ends is not None:
            left, right = ends
        else:
            if template is not None:
                left, right = (template.xs[0], template.upper[0]), (template.xs[-1], template.upper[-1])
            left, right = refine_corners(luminance, region.box, left, right, skin, work.reach, p.corners)
        if locating:
            # First sight: the landmarks were detected on this very frame, a second measure of
            # the corners (while tracking they are a few frames old and the corners move).
            spread = p.prior.corner_spread * work.prior.width * work.sx
            left = _fused_corner(left, work.detected[0], spread)
            right = _fused_corner(right, work.detected[1], spread)
        if template is not None:
            work.outer0 = _between_corners(template, left, right)
        else:
            work.outer0 = initial_outer(left, right, top, bottom, x_start, p.snake.points_per_lip, p.snake)
        work.maps = edge_potentials(*gradient_maps(hue, luminance, p.snake.smoothing), p.snake)
        work.centre_y = 0.5 * (region.box[1] + region.box[3])
        outer, _ = converge_outer(work.outer0, work.maps, work.centre_y, p.snake)
        work.skin_hue = float(self._mouth.centres[FACE, 0])
        middle = _middle_third(outer, region.mask, luminance, hue)
        teeth = _teeth_above(middle, work.skin_hue, 0.5 * (skin[0] + skin[1]), p)
        if teeth > 0:
            outer = lift_outer_upper(
                outer, teeth + p.upper_lip_above_teeth, work.maps, work.centre_y, p.snake
            )
            middle = _middle_third(outer, region.mask, luminance, hue)
        below = _lip_below_opening(middle, work.lip, work.skin_hue, p)
        if below > 0:
            outer = drop_outer_lower(outer, below, work.maps, work.centre_y, p.snake)
            middle = _middle_third(outer, region.mask, luminance, hue)
        work.outer, work.middle = outer, middle

    def _inner_contour(self, work: _Work) -> None:
        """The inner snake, started inside the outer contour at the lips' thickness."""
        p = self.params
        up_t, lo_t = _lip_thickness(work.middle, work.skin_hue)
        inner0 = initial_inner(work.outer, up_t, lo_t, p.snake)
        work.inner, _ = converge_inner(inner0, work.outer, work.maps, work.centre_y, p.snake)
        if work.stages:
            work.stages.initial_outer, work.stages.outer = work.outer0, work.outer
            work.stages.initial_inner, work.stages.inner = inner0, work.inner

    def _middle_shift(self, work: _Work) -> float:
        """Where the lips' middle lies from the corners' midpoint (a share of the mouth's width
        along it): the nose's parallax (middle_shift), moved toward the mouth's own mirror axis
        where the mouth mirrors well about one near it."""
        p, shift, outer = self.params.prior, self._face.middle_shift, work.outer
        if (outer.xs[-1] - outer.xs[0]) / work.sx < p.mirror_min_width:
            return shift
        seen = mirror_axis(
            work.luminance, (outer.xs[0], outer.upper[0]), (outer.xs[-1], outer.upper[-1]), p.mirror
        )
        if seen is not None:
            axis, score = seen
            if score >= p.mirror_min_score and abs(axis - shift) <= p.mirror_max_disagreement:
                shift += p.mirror_weight * (axis - shift)
        return shift

    def _control_points(self, work: _Work, result: FrameResult, tracking: bool) -> str | None:
        """The six control points at the mouth's middle abscissa, the contours and the box, in
        frame pixels (mapped in one go), checked against the face's geometry; why they are
        not this face's mouth, if so."""
        outer, inner, region = work.outer, work.inner, work.region
        shift = self._middle_shift(work)
        x_mid = 0.5 * (outer.xs[0] + outer.xs[-1]) + shift * (outer.xs[-1] - outer.xs[0])
        ou, ol = outer.at(x_mid)
        iu, il = inner.at(x_mid)
        work_pts = np.array(
            [
                (outer.xs[0], outer.upper[0]),
                (outer.xs[-1], outer.upper[-1]),
                (x_mid, ou),
                (x_mid, ol),
                (x_mid, iu),
                (x_mid, il),
                (region.box[0], region.box[1]),
                (region.box[2], region.box[3]),
                (region.box[2], region.box[1]),
                (region.box[0], region.box[3]),
            ]
        )
        op, ip = outer.polygon(), inner.polygon()
        every = np.concatenate([work_pts, op, ip])
        fx, fy = work.to_frame(every[:, 0], every[:, 1])
        mapped = np.stack([fx, fy], axis=1)
        if not np.isfinite(mapped).all():
            return "snake diverged"
        points = {
            name: (float(x), float(y)) for name, (x, y) in zip(POINT_NAMES, mapped[:6].tolist(), strict=True)
        }
        problem = work.prior.disagreement(points)
        if not problem and tracking and work.prior.deviation(points) > self.params.prior.track_deviation:
            problem = "mouth far from where the face's landmarks put it"
        if problem:
            # Not this face's mouth (a nostril, a moustache, a collar): lost, never tracked.
            return problem
        # The box in frame pixels: the bounds of the region box's four corners (the same two
        # corners for a level region, the box around the turned one otherwise).
        corners = mapped[6:10]
        (bx0, by0), (bx1, by1) = corners.min(axis=0).tolist(), corners.max(axis=0).tolist()
        result.status = "tracked"
        result.centres = self._mouth.centres
        result.hue_space = self._hue_space()
        result.middle_shift = shift
        result.points = points
        result.outer = mapped[10 : 10 + len(op)]
        result.inner = mapped[10 + len(op) :]
        result.bbox = (bx0, by0, bx1, by1)
        return None

    def _remember(self, bgr: np.ndarray, work: _Work, result: FrameResult) -> None:
        """What the next frame starts from: the box, the mouth's size, the Lucas-Kanade points
        and the grey window around the mouth."""
        self._mouth.box = result.bbox
        x0, y0, x1, y1 = work.region.box
        self._mouth.size = ((x1 - x0 + 1) / work.sx, (y1 - y0 + 1) / work.sx)
        # Points for Lucas-Kanade in the next frame: corners and outer contour samples,
        # and the window around the mouth that both frames will be cropped to.
        step = max(1, len(result.outer) // 8)
        taken = np.arange(0, len(result.outer), step)
        self._mouth.lk_points = result.outer[taken].astype(np.float32)
        # The corners move the box but join no lip component: one may sit in a commissure's
        # shadow beside the lip map (corners._pocket), and joining what it touches would take
        # that shadow and, through the next region, the folds beside it into the mouth.
        self._mouth.lk_joins = (taken != 0) & (taken != len(work.outer.xs) - 1)
        window = self._lk_window(bgr.shape)
        if window is not None:
            wx, wy, ww, wh = window
            grey_halvings = halvings(self._face.detected.box[2], self.params.motion)
            self._mouth.grey = GreyWindow(bgr, (wx, wy, wx + ww, wy + wh), grey_halvings)

    def _implausible(
        self, region: LipRegion, lip: np.ndarray, scale: float, prior: face_framing.MouthPrior
    ) -> str | None:
        x0, y0, x1, y1 = region.box
        bw, bh = x1 - x0 + 1, y1 - y0 + 1
        if bw < 8:
            return f"lip region too small ({bw} px wide)"
        # A rounded "oh" is about as tall as wide (the dev photos' mouths: at most 1.34 times
        # as tall as wide, the box of their lips less).
        if bw < 0.7 * bh:
            return "lip region is not a mouth (taller than wide)"
        if cv2.countNonZero(lip.view(np.uint8)) > 0.6 * lip.size:
            return "lip class covers most of the search area (no contrast between lips and skin)"
        # (The box holds the faded ends the corners' search trims: a fifth of slack.)
        if bw / scale > 1.2 * prior.geometry.width_range[1] * prior.eyes:
            return "lip region too wide for the face"
        if bh / scale > prior.geometry.max_height * prior.eyes:
            return "lip region too tall for the face"
        return None


def _template_contour(prior: face_framing.MouthPrior, to_work, n: int) -> Contour:
    """The outer contour where the face's landmarks put the lips (MouthPrior.template), in
    working pixels: n points a lip, between the detected corners."""
    u, upper, lower = prior.template(n)
    ux, uy = to_work(*prior.to_frame(u, upper))
    _, ly = to_work(*prior.to_frame(u, lower))
    return Contour(np.asarray(ux, float), np.asarray(uy, float), np.asarray(ly, float))


def _template_region(
    template: Contour, lip: np.ndarray, p: PriorParams, luminance: np.ndarray, classes: np.ndarray
) -> LipRegion | None:
    """The template's box, and as the mouth's mask the lip pixels inside its outline; None when
    the mouth does not show there.

    It shows as lip pixels, a share ``p.template_min_lips`` of the outline's. Lips the hue does
    not tell from the skin (a beard's skin as red as the lips, pale lips in warm light) still
    show as the dark line where they meet (corners.dark_line, thresholded against the luminance
    of the face class in ``classes``): running through the outline's middle across
    ``p.template_min_line`` of its width or more, and wider than tall, it confirms the mouth,
    and the whole outline is the mask the snakes start from. A mouth painted over or hidden by
    plain skin shows neither."""
    h, w = lip.shape
    outline = np.zeros((h, w), np.uint8)
    cv2.fillPoly(outline, [np.round(template.polygon() * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
    inside = outline.view(bool)
    if not inside.any():
        return None
    ys, xs = np.nonzero(inside)
    box = (int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max()))
    mask = lip & inside
    if mask.sum() < max(12, p.template_min_lips * inside.sum()):
        if not _line_between_lips(luminance, classes == FACE, box, inside, p.template_min_line):
            return None
        mask = inside
    return LipRegion(box=box, mask=mask, peak=None)


def _line_between_lips(
    luminance: np.ndarray, skin: np.ndarray, box, inside: np.ndarray, share: float
) -> bool:
    """Whether the dark line where the lips meet (or the opening between them) meets the
    outline ``inside`` and runs across at least ``share`` of its ``box``'s width, wider than
    tall, within half the box's height above and below it: the outline comes from the
    landmarks, and lies a few pixels off a closed mouth's line as often as not (the dev clips
    mirrored lost 13 frames so, TUNING.md)."""
    line = dark_line(luminance, box, float(np.mean(side_skin(luminance, skin, box))))
    if line is None:
        return False
    if not (line & inside).any():
        return False
    x0, y0, x1, y1 = box
    pad = (y1 - y0 + 1) // 2
    near = line[max(0, y0 - pad) : y1 + pad + 1, x0 : x1 + 1]
    ys, xs = np.nonzero(near)
    width, height = xs.max() - xs.min() + 1, ys.max() - ys.min() + 1
    return bool(width >= share * (box[2] - box[0] + 1) and width > height)


def _between_corners(template: Contour, left, right) -> Contour:
    """The template's curves moved onto other corners: each curve's rise above (or fall below)
    the line between its corners kept, along the new line."""
    n = len(template.xs)
    t = np.linspace(0.0, 1.0, n)
    xs = left[0] + t * (right[0] - left[0])
    line = template.upper[0] + t * (template.upper[-1] - template.upper[0])
    new_line = left[1] + t * (right[1] - left[1])
    span = np.linspace(template.xs[0], template.xs[-1], n)
    upper = new_line + np.interp(span, template.xs, template.upper) - line
    lower = new_line + np.interp(span, template.xs, template.lower) - line
    upper[0] = lower[0] = left[1]
    upper[-1] = lower[-1] = right[1]
    return Contour(xs, upper, np.maximum(lower, upper))


def _mouth_grid(prior: face_framing.MouthPrior, to_frame, shape) -> tuple[np.ndarray, np.ndarray]:
    """The mouth coordinates (u, v) of every working pixel (see face.MouthPrior). Both maps are
    affine (a crop and a scale, or a turn), so three pixels give them."""
    h, w = shape
    fx, fy = to_frame(np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]))
    u, v = prior.to_mouth(fx, fy)
    cols, rows = np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32)[:, None]
    return (
        np.float32(u[0]) + np.float32(u[1] - u[0]) * cols + np.float32(u[2] - u[0]) * rows,
        np.float32(v[0]) + np.float32(v[1] - v[0]) * cols + np.float32(v[2] - v[0]) * rows,
    )


def _fused_corner(found, detected, spread: float) -> tuple[float, float]:
    """A corner the chain found and the face detector's, combined: the detector's weight grows
    from 0 (the two agree) to one half (far apart) with the squared distance over ``spread``
    squared (working pixels)."""
    d2 = (found[0] - detected[0]) ** 2 + (found[1] - detected[1]) ** 2
    w = 0.5 * d2 / (d2 + spread * spread)
    return ((1 - w) * found[0] + w * detected[0], (1 - w) * found[1] + w * detected[1])


def _corner_reach(detected, slack: float, width: int) -> tuple[int, int]:
    """The working columns the mouth may span: ``slack`` (working pixels, PriorParams.corner_slack of the
    mouth) beyond the detected corners (working pixels)."""
    (lx, _), (rx, _) = detected
    return max(0, int(math.floor(lx - slack))), min(width - 1, int(math.ceil(rx + slack)))


def middle_shift(face: face_framing.Face, p: PriorParams) -> float:
    """How far the lips' middle lies from the corners' midpoint along the mouth, as a fraction
    of the mouth's width, for a face as detected (see PriorParams.middle_parallax)."""
    nose = face_framing.MouthPrior.of(face, p.geometry).nose_u
    turn = math.copysign(max(0.0, abs(nose) - p.nose_noise), nose)
    return max(-p.max_middle_shift, min(p.max_middle_shift, p.middle_parallax * turn))


def _inside(grid, zone: tuple[float, float, float]) -> np.ndarray:
    """Which working pixels (their mouth coordinates ``grid``) lie in ``zone``: an ellipse's
    centre across the mouth and its semi-axes along and across it."""
    u, v = grid
    c, a, b = zone
    return np.square(u / a) + np.square((v - c) / b) <= 1.0


def _prior_weight(prior: face_framing.MouthPrior, grid, spread: tuple[float, float]) -> np.ndarray:
    """How likely the face makes a mouth at each working pixel (0..1): a Gaussian about the
    lips' usual middle, nothing above the nose."""
    u, v = grid
    su, sv = spread
    weight = np.exp(-0.5 * (np.square(u / su) + np.square((v - prior.geometry.centre_v) / sv)))
    weight[v < prior.top_v] = 0.0
    return weight


def compile_loops(notice: Callable[[], None] | None = None, warm_up: bool = True) -> None:
    """Compile the chain's loops (kernels.compile_kernels): the built ones where they are
    built (a millisecond), else numba's JIT, which with ``warm_up`` tracks a drawn mouth for
    three frames, so that each is compiled, on the first run after installing (about 10 s),
    or loaded from numba's cache (a fifth of a second in all), before the real work and its
    progress bar start; without, each loads at its first call (a job without a bar to stall:
    only the loops the footage needs are loaded). ``notice`` is called when that takes over
    a second, to say why nothing moves."""
    timer = threading.Timer(1.0, notice) if notice is not None else None
    if timer is not None:
        timer.daemon = True
        timer.start()
    try:
        compile_kernels(_track_a_drawn_mouth if warm_up else None)
    finally:
        if timer is not None:
            timer.cancel()


def _track_a_drawn_mouth() -> None:
    """Three frames of a drawn mouth: through every loop of the chain."""
    # A face box that puts the drawn mouth where a face's mouth corners usually are.
    tracker = Tracker(TrackerParams(face=face_framing.Face.box_around_mouth((50, 70), (110, 70))))
    noise = np.random.default_rng(0).normal(0.0, 2.0, (120, 160, 3))
    for shift in range(3):  # the first frame finds the mouth, the next ones track it
        image = np.full((120, 160, 3), (120, 150, 200), np.float64)
        cv2.ellipse(image, (80 + shift, 70), (30, 9), 0, 0, 360, (95, 90, 170), -1, cv2.LINE_AA)
        cv2.line(image, (52 + shift, 70), (108 + shift, 70), (60, 55, 100), 1, cv2.LINE_AA)
        tracker.track(np.clip(image + noise, 0, 255).astype(np.uint8), shift)


def _corners_and_profiles(mask: np.ndarray, box):
    """Lip corners from the lip map and, per column of the box, the first and last lip row."""
    x0, _, x1, _ = box
    top, bottom, left_y, right_y = _lip_profiles(mask, x0, x1)
    return (float(x0), left_y), (float(x1), right_y), top, bottom, x0


@kernel("b1[:, :], i8, i8")
def _lip_profiles(mask, x0, x1):
    """Per column from x0 to x1, the first and last lip row (NaN without), and the corners'
    ordinates: the middle of the lip pixels in the outermost columns (a twentieth of the
    width and one more at each end; the box's end columns have lip pixels)."""
    h = mask.shape[0]
    n = x1 - x0 + 1
    top, bottom = np.full(n, np.nan), np.full(n, np.nan)
    for j in range(n):
        for r in range(h):
            if mask[r, x0 + j]:
                top[j] = r
                break
        for r in range(h - 1, -1, -1):
            if mask[r, x0 + j]:
                bottom[j] = r
                break
    k = max(1, n // 20)
    ends = []
    for lo, hi in ((0, min(n, k + 1)), (max(0, n - k - 1), n)):
        total, count = 0.0, 0
        for j in range(lo, hi):
            if np.isfinite(top[j]):
                total += 0.5 * (top[j] + bottom[j])
                count += 1
        ends.append(total / count if count else np.nan)
    return top, bottom, ends[0], ends[1]


class _MiddleThird(NamedTuple):
    """The mouth's middle third, where the lips' thickness and the teeth are read: its first
    column, per column of it the outer curves' rows and the mean luminance of the lip pixels
    between them, and the maps (whole)."""

    first: int
    top: np.ndarray  # (n,) int
    bottom: np.ndarray  # (n,) int
    mask: np.ndarray  # (H, W) bool: the lip map
    luminance: np.ndarray  # (H, W)
    hue: np.ndarray  # (H, W)
    lip_luminance: np.ndarray  # (n,)


def _middle_third(
    outer: Contour, mask: np.ndarray, luminance: np.ndarray, hue: np.ndarray
) -> _MiddleThird | None:
    """The middle third of the mouth between the outer curves; None when it has no column."""
    h, w = mask.shape
    xs = outer.xs
    third = (xs[-1] - xs[0]) / 3
    c0, c1 = max(0, int(np.ceil(xs[0] + third))), min(w - 1, int(xs[-1] - third))
    if c1 < c0:
        return None
    x = np.arange(c0, c1 + 1)
    top = np.clip(np.rint(np.interp(x, xs, outer.upper)), 0, h - 1).astype(np.intp)
    bottom = np.clip(np.rint(np.interp(x, xs, outer.lower)), 0, h - 1).astype(np.intp)
    return _MiddleThird(
        c0, top, bottom, mask, luminance, hue, _lip_luminance(mask, luminance, c0, top, bottom)
    )


# The middle third's column scans, compiled: a few dozen columns of a few dozen rows each,
# where numpy's per-call cost is most of the work (see snake._iterate_pair).


@kernel("b1[:, :], f4[:, :], i8, i8[:], i8[:]")
def _lip_luminance(mask, luminance, first, top, bottom):
    """Per column, the mean luminance of the lip pixels between the outer curves (0 without)."""
    out = np.empty(top.size)
    for j in range(top.size):
        total, count = 0.0, 0
        for r in range(top[j], bottom[j] + 1):
            if mask[r, first + j]:
                total += luminance[r, first + j]
                count += 1
        out[j] = total / max(1, count)
    return out


@kernel("f4[:, :], f4[:, :], f8[:], i8, i8[:], f8, i8")
def _teeth_runs(hue, luminance, lip_luminance, first, top, hue_above, reach):
    """Per column, how far the run of teeth that starts within ``reach`` rows above the outer
    upper curve reaches above it (rows), or -1 where none does. Teeth: a hue above
    ``hue_above`` and brighter than the column's lip pixels."""
    out = np.full(top.size, -1, np.intp)
    for j in range(top.size):
        c = first + j
        start = -1
        for r in range(top[j] - 1, max(top[j] - reach, 0) - 1, -1):
            if hue[r, c] > hue_above and luminance[r, c] > lip_luminance[j]:
                start = r
                break
        if start < 0:
            continue
        run_top = 0
        for r in range(start - 1, -1, -1):
            if not (hue[r, c] > hue_above and luminance[r, c] > lip_luminance[j]):
                run_top = r + 1
                break
        out[j] = top[j] - run_top
    return out


@kernel("b1[:, :], f4[:, :], f4[:, :], f8[:], i8, i8[:], i8[:], f8")
def _lip_runs(mask, luminance, hue, lip_luminance, first, top, bottom, skin_hue):
    """Per column at least two rows tall, the upper and lower lips' thickness (see
    _lip_thickness): from the outer curves to the gap in the lip map when it is an opening
    (to the opening's own pixels in a column the lip map leaves out), else to the darkest row
    strictly between the curves (the first of equals)."""
    ups, lows = np.empty(top.size), np.empty(top.size)
    k = 0
    for j in range(top.size):
        t, b, c = top[j], bottom[j], first + j
        if b - t < 2:
            continue
        gap_first, gap_last, open_first, open_last, lips = -1, -1, -1, -1, False
        for r in range(t, b + 1):
            if mask[r, c]:
                lips = True
            else:
                if gap_first < 0:
                    gap_first = r
                gap_last = r
                if hue[r, c] > skin_hue or luminance[r, c] < lip_luminance[j]:
                    if open_first < 0:
                        open_first = r
                    open_last = r
        if open_first >= 0 and not lips:
            # No lip pixel in the column (lips the lip map leaves out: a beard's pale lips):
            # the lips are what lies between the opening and the outer curves.
            ups[k], lows[k] = open_first - t, b - open_last
        elif open_first >= 0:
            ups[k], lows[k] = gap_first - t, b - gap_last
        else:
            darkest, value = t + 1, np.inf
            for r in range(t + 1, b):
                if luminance[r, c] < value:
                    darkest, value = r, luminance[r, c]
            ups[k], lows[k] = darkest - t, b - darkest
        k += 1
    return ups[:k], lows[:k]


def _teeth_above(
    middle: _MiddleThird | None, skin_hue: float, skin_luminance: float, p: TrackerParams
) -> float:
    """How far teeth reach above the outer upper curve (rows; the median over the middle
    third's columns), when in most of those columns they lie right above it: 0 otherwise.

    Teeth are never outside the lips, so such a curve is on their lower edge. Teeth are
    brighter than the lips and than the skin (``skin_luminance``): beside dark lips (lipstick)
    the skin above them is brighter than the lips too, and of a hue beyond the skin class's
    centre where light falls on it (the WDA clip: the outer upper curve lifted into the skin)."""
    if middle is None:
        return 0.0
    runs = _teeth_runs(
        middle.hue,
        middle.luminance,
        np.maximum(middle.lip_luminance, skin_luminance),
        middle.first,
        middle.top,
        _opening_hue(skin_hue, p),
        p.teeth_reach,
    )
    return _in_most_columns(runs)


@kernel("b1[:, :], f4[:, :], i8, i8[:], f8, i8")
def _lip_runs_below(lip, hue, first, bottom, hue_above, reach):
    """Per column, how far the run of lip pixels that starts within ``reach`` rows below the
    outer lower curve reaches below it (rows), where the opening (a hue above ``hue_above``:
    teeth or the cavity) lies within ``reach`` rows above the curve; -1 elsewhere."""
    h = lip.shape[0]
    out = np.full(bottom.size, -1, np.intp)
    for j in range(bottom.size):
        c, b = first + j, bottom[j]
        opening = False
        for r in range(max(b - reach, 0), b):
            if hue[r, c] > hue_above:
                opening = True
                break
        if not opening:
            continue
        start = -1
        for r in range(b + 1, min(b + reach, h - 1) + 1):
            if lip[r, c]:
                start = r
                break
        if start < 0:
            continue
        end = start
        while end + 1 < h and lip[end + 1, c]:
            end += 1
        out[j] = end - b
    return out


def _lip_below_opening(
    middle: _MiddleThird | None, lip: np.ndarray, skin_hue: float, p: TrackerParams
) -> float:
    """How far the lower lip reaches below the outer lower curve (rows; the median over the
    middle third's columns), when in most of those columns the curve has the opening right
    above it and lip pixels right below: 0 otherwise.

    The curve is then on the lower lip's inner edge, where the teeth's or the cavity's
    brightness step is stronger than the lip's edge on the chin (wide smiles, an open mouth
    whose lower lip the lip map holds apart from the mouth's component)."""
    if middle is None:
        return 0.0
    runs = _lip_runs_below(
        lip,
        middle.hue,
        middle.first,
        middle.bottom,
        _opening_hue(skin_hue, p),
        p.teeth_reach,
    )
    return _in_most_columns(runs)


def _in_most_columns(runs: np.ndarray) -> float:
    """The median of the columns' runs (-1: a column without one) when most columns have one,
    else 0."""
    found = runs[runs >= 0]
    if 2 * found.size <= runs.size:
        return 0.0
    return float(median(found))


def _opening_hue(skin_hue: float, p: TrackerParams) -> float:
    """The hue beyond which a pixel is the mouth's opening (teeth or the cavity), not skin:
    TrackerParams.teeth_hue_share of the way from the skin's hue to Eq. 2's 255."""
    return skin_hue + p.teeth_hue_share * (255.0 - skin_hue)


def _lip_thickness(middle: _MiddleThird | None, skin_hue: float) -> tuple[float, float]:
    """Upper and lower lip thickness (pixels) in the middle third of the mouth.

    Along each column, the lip run down from the outer upper contour and up from
    the outer lower contour, when the gap between them in the lip map is an opening:
    it holds a pixel darker than the column's lip pixels (the cavity) or of a hue
    beyond the skin's (``skin_hue``, the face class's centre: teeth). A column with no
    gap, or whose gap is neither (a pale lip that the lip map leaves out), is a closed
    mouth and splits at its darkest row, where the lips meet. A column the lip map leaves
    out whole (pale lips in a beard) has lips between its opening's pixels and the curves.
    (Only an opening counts as a gap: a pale lower lip left out of the lip map is a gap
    of skin hue and lip brightness; on tpsmm frames 150-166 the inner contour started on
    the outer lower curve and stayed there, its lower point 11 % off.)
    """
    if middle is None:
        return 0.0, 0.0
    m = middle
    ups, lows = _lip_runs(m.mask, m.luminance, m.hue, m.lip_luminance, m.first, m.top, m.bottom, skin_hue)
    if ups.size == 0:
        return 0.0, 0.0
    return float(median(ups)), float(median(lows))

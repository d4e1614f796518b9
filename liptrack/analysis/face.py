"""Face framing: OpenCV's YuNet detector (a box and five landmarks), and the mouth prior.

The paper assumes an optimal framing of the face from a separate tool. YuNet (Wu, Peng, Yu,
2023; OpenCV Zoo, MIT licence, shipped in ``liptrack/models`` with its licence) gives the face
box, the eyes, the nose tip and the mouth corners. The landmarks are a coarse but reliable place
for the mouth (its corners within about a tenth of the mouth's width): the :class:`MouthPrior`
says where the lip chain must look and what a mouth there may look like, and the chain's hue
analysis finds the lips themselves.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .lux import lux_luminance
from .resample import turned_region

Box = tuple[int, int, int, int]  # x, y, w, h in frame pixels

MODEL = Path(__file__).resolve().parents[1] / "models" / "face_detection_yunet_2023mar.onnx"

#: YuNet's five landmarks, named by the image's sides (``mouth_left`` is the image's left
#: corner, the subject's right, as ``corner_left`` of the control points).
LANDMARKS = ("eye_left", "eye_right", "nose", "mouth_left", "mouth_right")


@dataclass(frozen=True)
class DetectorParams:
    """How YuNet is run: the sizes it searches at and the scores it keeps."""

    #: A whole frame is searched reduced to at most this many pixels on its longer side (YuNet
    #: finds faces of about 10 to 300 pixels at its input: 12 ms at 320 x 256 on one core),
    #: and, when that finds nothing, at this larger size (a small face in a wide shot: 43 ms).
    search_sides: tuple[int, ...] = (320, 640)
    #: A search near a known face crops twice the face around it and reduces it (or enlarges
    #: it: max_enlarge) so the face is about this many pixels wide. YuNet's landmarks are finer
    #: on a larger face (its mouth corners against the 150 dev photos' annotations, median
    #: error in % of the mouth width, for faces of 80 / 120 / 160 / 200 / 240 pixels: 13.0 /
    #: 11.8 / 10.0 / 9.1 / 8.5), and dearer (9 / 13 / 16 / 22 / 30 ms a photo): the face a mouth
    #: is looked for in is found at ``fine_width``; the re-checks while a mouth is tracked,
    #: which only confirm the face, at ``recheck_width``.
    fine_width: int = 240
    recheck_width: int = 120
    #: A face found smaller than that is enlarged to it, up to ``max_enlarge`` times, when it
    #: must grow by ``enlarge_from`` or more (a few per cent more only resample the picture)
    #: and is at least ``enlarge_faces_from`` pixels wide. Enlarged, YuNet's landmarks are
    #: nearly a large face's: its mouth corners against the dev photos' annotations, the photos
    #: reduced to 0.7 / 0.5 / 0.3 / 0.2 / 0.14 of their size (faces of 285 / 202 / 124 / 82 / 59
    #: pixels), 8.82 / 9.22 / 11.57 / 12.63 / 11.90 % of the mouth width as they are, 8.51 / 8.37
    #: / 9.02 / 9.86 / 12.39 enlarged to 240 pixels up to twice (8.63 at full size, reduced to
    #: 240): a face under a third of ``fine_width`` has too few pixels to gain (TUNING.md).
    max_enlarge: float = 2.0
    enlarge_from: float = 1.25
    enlarge_faces_from: int = 80
    #: A face whose eyes' line turns further than this (degrees) from the image's rows is
    #: looked at again in the region turned level by that roll (detect_level): YuNet learnt
    #: upright faces. Its mouth corners against the annotations of the 153 dev photos turned by
    #: -30 to 30 degrees (median error in % of the mouth width, direct / levelled), by the
    #: face's whole roll: 0-5: 8.35 / 8.77, 5-10: 8.84 / 9.00, 10-15: 8.98 / 8.96, 15-20: 9.92 /
    #: 8.31, 20-25: 10.75 / 8.68, 25-30: 12.86 / 9.07, 30-35: 17.19 / 8.64 (TUNING.md).
    level_roll: float = 15.0
    #: Faces YuNet scores below this are not faces (its own demo's threshold is 0.9 for a
    #: precise box; the dev photos' faces scored 0.91 at the least) ...
    score_threshold: float = 0.6
    #: ... and of two boxes overlapping more than this, the lower-scored is dropped.
    nms_threshold: float = 0.3
    #: The landmarks' usual place in a YuNet box (fractions of its width and height, LANDMARKS
    #: order; the median over the 150 dev photos), for a face box given without landmarks
    #: (``--face``, a detector that found nothing in the box), and those boxes' usual height
    #: over width.
    landmarks_in_box: tuple[tuple[float, float], ...] = (
        (0.27, 0.385),
        (0.725, 0.386),
        (0.496, 0.592),
        (0.308, 0.74),
        (0.698, 0.735),
    )
    box_aspect: float = 1.3


DETECTOR = DetectorParams()


@dataclass(frozen=True)
class Face:
    """A detected face: its box (x, y, w, h, frame pixels), the five landmarks ((5, 2), frame
    pixels, in LANDMARKS order) and the detector's score (1 for a box given by the user)."""

    box: tuple[float, float, float, float]
    landmarks: np.ndarray
    score: float = 1.0

    @classmethod
    def from_box(cls, box, detector: DetectorParams = DETECTOR) -> Face:
        """A face box without landmarks: the landmarks where they usually lie in it."""
        x, y, w, h = (float(v) for v in box)
        usual = np.array(detector.landmarks_in_box)
        return cls((x, y, w, h), np.array([x, y]) + usual * [w, h])

    @staticmethod
    def box_around_mouth(left, right, detector: DetectorParams = DETECTOR) -> Box:
        """The face box (x, y, w, h) whose usual landmarks (DetectorParams.landmarks_in_box,
        box_aspect) put the mouth corners at ``left`` and ``right`` (x, y): the face of a drawn
        mouth, around which no detector finds one (the box may reach outside the picture)."""
        (ul, vl), (ur, vr) = detector.landmarks_in_box[3], detector.landmarks_in_box[4]
        w = (right[0] - left[0]) / (ur - ul)
        h = detector.box_aspect * w
        y = 0.5 * (left[1] + right[1]) - 0.5 * (vl + vr) * h
        return (round(left[0] - ul * w), round(y), round(w), round(h))

    @property
    def int_box(self) -> Box:
        x, y, w, h = self.box
        return (round(x), round(y), max(1, round(w)), max(1, round(h)))

    def landmark(self, name: str) -> np.ndarray:
        return self.landmarks[LANDMARKS.index(name)]

    @property
    def roll(self) -> float:
        """The head's roll (radians, the image's y down): the line through the eyes."""
        return eyes_roll(self.landmarks)

    def moved(self, matrix: np.ndarray) -> Face:
        """The face moved by a 2x3 similarity of the frame (the head tracker's step)."""
        m = np.asarray(matrix, np.float64)
        points = self.landmarks @ m[:, :2].T + m[:, 2]
        x, y, w, h = self.box
        (a, b, tx), (c, d, ty) = m.tolist()
        scale = math.sqrt(abs(a * d - b * c))
        cx, cy = x + w / 2, y + h / 2
        cx, cy = a * cx + b * cy + tx, c * cx + d * cy + ty
        return Face((cx - scale * w / 2, cy - scale * h / 2, scale * w, scale * h), points, self.score)

    def mirrored(self, width: int) -> Face:
        """The face as on the frame mirrored left to right (``width`` pixels wide)."""
        return Face(mirrored_box(self.box, width), mirrored_landmarks(self.landmarks, width), self.score)


def eyes_roll(landmarks: np.ndarray) -> float:
    """The roll (radians, the image's y down) of the line through the eyes of five landmarks."""
    (lx, ly), (rx, ry) = landmarks[0], landmarks[1]
    return math.atan2(ry - ly, rx - lx)


#: The usual chromaticity of skin under white light, (b, g, r) / (b + g + r): the median of
#: the dev photos' cheeks (r 0.42, g 0.31, b 0.27), where the skin-locus literature puts it.
SKIN_CHROMATICITY = (0.27, 0.31, 0.42)


def cheeks(bgr: np.ndarray, face: Face) -> np.ndarray | None:
    """The median BGR colour of the face's cheeks (below each eye, beside the mouth corner
    under it, a patch a sixth of the eyes' distance across), or None off the frame."""
    eye_l, eye_r, nose, mouth_l, mouth_r = np.asarray(face.landmarks, float)
    radius = max(2, int(0.08 * np.hypot(*(eye_r - eye_l))))
    h, w = bgr.shape[:2]
    patches = []
    for eye, corner in ((eye_l, mouth_l), (eye_r, mouth_r)):
        x, y = 0.5 * (eye + corner) + [0.3 * (corner[0] - nose[0]), 0.0]
        x0, y0 = max(0, int(x) - radius), max(0, int(y) - radius)
        x1, y1 = min(w, int(x) + radius), min(h, int(y) + radius)
        if x1 > x0 and y1 > y0:
            patches.append(bgr[y0:y1, x0:x1].reshape(-1, 3))
    if not patches:
        return None
    return np.median(np.concatenate(patches), axis=0)


def skin_balance(
    bgr: np.ndarray, face: Face, chromaticity: tuple[float, float, float] = SKIN_CHROMATICITY
) -> np.ndarray | None:
    """Channel gains (B, G, R) for a face whose own skin is not reddish: Eq. 2 gives a hue
    only where red exceeds the luminance, which skin under a green or blue cast (or in a
    nearly grey picture) does not, so its lips and skin would be one class. The gains give
    the cheeks the usual ``chromaticity`` of skin (b, g, r) at their brightness; None
    for a face whose skin is reddish already (left as it is)."""
    skin = cheeks(bgr, face)
    if skin is None or skin.sum() <= 0:
        return None
    pixel = np.rint(skin).astype(np.uint8).reshape(1, 1, 3)
    if pixel[0, 0, 2] > lux_luminance(pixel)[0, 0]:  # Eq. 2's condition: the skin has a hue
        return None
    return (np.array(chromaticity) * float(skin.sum()) / np.maximum(skin, 1.0)).astype(np.float32)


def landmarks_json(landmarks: np.ndarray) -> dict:
    """Landmarks ((5, 2), LANDMARKS order) as the track file writes them: name -> [x, y]."""
    return {
        name: [round(float(x), 2), round(float(y), 2)]
        for name, (x, y) in zip(LANDMARKS, landmarks, strict=True)
    }


class FaceDetector:
    """YuNet through ``cv2.FaceDetectorYN``; one per thread (OpenCV's object is not shared)."""

    _local = threading.local()

    @classmethod
    def _net(cls, size: tuple[int, int], params: DetectorParams):
        net = getattr(cls._local, "net", None)
        if net is None:
            if not MODEL.exists():
                raise RuntimeError(f"{MODEL}: the face detector's model is missing from the package")
            net = cv2.FaceDetectorYN.create(
                str(MODEL), "", size, params.score_threshold, params.nms_threshold, 50
            )
            cls._local.net = net
        net.setInputSize(size)
        net.setScoreThreshold(params.score_threshold)
        net.setNMSThreshold(params.nms_threshold)
        return net

    @classmethod
    def detect(
        cls, bgr: np.ndarray, scale: float = 1.0, origin=(0, 0), params: DetectorParams = DETECTOR
    ) -> list[Face]:
        """Faces in ``bgr`` searched at ``scale``, as faces of the frame ``bgr`` sits in at
        ``origin`` (x, y)."""
        full = bgr.shape[1], bgr.shape[0]
        if scale != 1.0:
            size = (max(1, round(full[0] * scale)), max(1, round(full[1] * scale)))
            bgr = cv2.resize(bgr, size, interpolation=cv2.INTER_AREA if scale < 1.0 else cv2.INTER_LINEAR)
        h, w = bgr.shape[:2]
        if min(h, w) < 16:
            return []
        _, rows = cls._net((w, h), params).detect(np.ascontiguousarray(bgr))
        if rows is None:
            return []
        s = np.array([w / full[0], h / full[1]])
        ox, oy = origin
        faces = []
        for row in rows:
            box = row[:4].reshape(2, 2) / s  # edges scale as edges, ...
            # ... and a landmark's pixel centre maps to the centre of the pixels it covers.
            points = (row[4:14].reshape(5, 2) + 0.5) / s - 0.5 + (ox, oy)
            x, y, bw, bh = box.ravel().tolist()
            faces.append(Face((x + ox, y + oy, bw, bh), points, float(row[14])))
        return faces


def detect_face(
    bgr: np.ndarray,
    near: Face | None = None,
    face_width: int | None = None,
    params: DetectorParams = DETECTOR,
) -> Face | None:
    """The face in a BGR frame, or None.

    Without ``near``: the largest face of the whole frame (found reduced to
    ``params.search_sides``, then looked at again near where it is). With ``near`` (the face
    followed so far, or a box the user gave): the search runs around it, the face reduced to
    about ``face_width`` pixels (default ``params.fine_width``), and returns the face that
    overlaps it most (at least a third), or None: a speaker is followed, never swapped for
    another face. A face found rolled further than ``params.level_roll`` is looked at again
    turned level (detect_level), and that look is the one returned.
    """
    h, w = bgr.shape[:2]
    face_width = params.fine_width if face_width is None else face_width
    if near is None:
        for side in params.search_sides:
            scale = min(1.0, side / float(max(h, w)))
            faces = FaceDetector.detect(bgr, scale, params=params)
            if faces:
                found = max(faces, key=lambda f: f.box[2] * f.box[3])
                return detect_face(bgr, found, face_width, params) or found
            if scale == 1.0:
                break
        return None
    x, y, fw, fh = near.box
    x0, y0 = max(0, int(x - fw / 2)), max(0, int(y - fh / 2))
    x1, y1 = min(w, int(x + 1.5 * fw) + 1), min(h, int(y + 1.5 * fh) + 1)
    if x1 - x0 < 16 or y1 - y0 < 16:
        return None
    scale = face_width / max(1.0, fw)
    if scale > 1.0:
        # A small face enlarged: YuNet's landmarks are finer on a larger face, even enlarged.
        enlarged = scale >= params.enlarge_from and fw >= params.enlarge_faces_from
        scale = min(params.max_enlarge, scale) if enlarged else 1.0
    faces = FaceDetector.detect(bgr[y0:y1, x0:x1], scale, (x0, y0), params)
    if not faces:
        return None
    best = max(faces, key=lambda f: overlap(f.box, near.box))
    if overlap(best.box, near.box) <= 0.3:
        return None
    if abs(math.degrees(best.roll)) > params.level_roll:
        # YuNet learnt upright faces, and its landmarks stray on a tilted head (its roll too,
        # short of the head's): looked at again in the region turned level by that roll.
        level = detect_level(bgr, best, scale, params)
        if level:
            again = max(level, key=lambda f: overlap(f.box, best.box))
            if overlap(again.box, near.box) > 0.3:
                best = again
    return best


def detect_level(bgr: np.ndarray, face: Face, scale: float, params: DetectorParams = DETECTOR) -> list[Face]:
    """The faces in the region around ``face`` (twice its box) turned level by its roll and
    resized by ``scale`` (detect_face's: reduced, or a small face enlarged), as faces of the
    frame: their landmarks turned back, each box the frame's box of the same size about its
    turned-back middle."""
    x, y, fw, fh = face.box
    image, to_frame, _ = turned_region(bgr, scale, face.roll, (x + fw / 2, y + fh / 2), (2 * fw, 2 * fh))
    faces = []
    for f in FaceDetector.detect(image, 1.0, params=params):
        lx, ly = to_frame(f.landmarks[:, 0], f.landmarks[:, 1])
        bx, by, bw, bh = f.box
        # The box's middle as a pixel position (its edges lie half a pixel outside its pixels).
        cx, cy = to_frame(bx + bw / 2 - 0.5, by + bh / 2 - 0.5)
        bw, bh = bw / scale, bh / scale
        box = (float(cx) + 0.5 - bw / 2, float(cy) + 0.5 - bh / 2, bw, bh)
        faces.append(Face(box, np.stack([lx, ly], axis=1), f.score))
    return faces


def overlap(a, b) -> float:
    """Intersection over union of two (x, y, w, h) boxes."""
    ix = max(0.0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = float(a[2] * a[3] + b[2] * b[3] - inter)
    return inter / union if union > 0 else 0.0


# -- the mouth prior ------------------------------------------------------------------------
#
# Mouth coordinates: u along the line through the detected corners, v across it (down the
# face), both in units of the detected corners' distance L, from their midpoint. Measured on the
# 150 dev photos (annotated points against YuNet's corners): the outer lips' middle lies at
# v = 0.14 (10th-90th percentile 0.01-0.24) and u = 0.01 (-0.08-0.11); the upper lip's outer
# edge at v = -0.04 (-0.20-0.07), the lower's at 0.31 (0.14-0.45); the true mouth is 1.02 L wide
# (0.84-1.21); the nose tip lies 0.49 L (0.41-0.61) above the corners' midpoint.


@dataclass(frozen=True)
class MouthGeometry:
    """Where a face's landmarks put its mouth, in mouth coordinates (above): measured on the
    150 dev photos, each value with its measure. The tracker's (PriorParams.geometry) travels
    with its frame results, so the loop checks a model's mouth against the same rules."""

    #: How far the search reaches: beyond the corners sideways (a detected corner is off by up
    #: to a quarter of the width, a smile widens the mouth), up to the nose (less
    #: ``nose_gap``, at most ``search_above``) and down past a wide-open lower lip.
    search_side: float = 0.45
    search_below: float = 0.85
    search_above: float = 0.4
    nose_gap: float = 0.12
    #: Where the outer lips' middle usually is (see above), the centre of the first lip box.
    centre_v: float = 0.14
    #: The six control points where a face's landmarks put them (the medians over the 150 dev
    #: photos: corners' v 0.02-0.03, the outer upper and lower lips' middle -0.05 and 0.29, the
    #: inner ones' 0.04 and 0.12), with their spread over faces and expressions (about half the
    #: 10th-90th percentiles' range of each coordinate: 0.08-0.15).
    template_points: tuple[tuple[str, tuple[float, float]], ...] = (
        ("corner_left", (-0.5, 0.025)),
        ("corner_right", (0.5, 0.025)),
        ("outer_upper", (0.0, -0.05)),
        ("outer_lower", (0.0, 0.29)),
        ("inner_upper", (0.0, 0.04)),
        ("inner_lower", (0.0, 0.12)),
    )
    template_spread: float = 0.1
    #: A mouth that agrees with the face: its width and height within these multiples of the
    #: distance between the eyes (annotated mouths are 0.51-1.19 times as wide and at most 1.06
    #: times as tall; YuNet's corners lie 0.73-0.98 eyes apart), its middle within
    #: ``max_offset_u`` of the detected corners' midpoint along the mouth and within
    #: ``v_range`` across it (the lips' middle is never far above their line), below the nose.
    width_range: tuple[float, float] = (0.45, 1.45)
    max_height: float = 1.3
    max_offset_u: float = 0.35
    v_range: tuple[float, float] = (-0.2, 0.55)
    #: ... the upper lip's middle no lower than this below the corners' line (annotated: at
    #: most 0.13; the jaw opens the lower lip, not the upper), and each corner within these
    #: bounds of |u| and of v (annotated: 0.29-0.73 and -0.16-0.29 for 99 % of the photos).
    max_upper_v: float = 0.25
    corner_u: tuple[float, float] = (0.15, 0.9)
    corner_v: tuple[float, float] = (-0.4, 0.45)

    def template(self, name: str) -> tuple[float, float]:
        """Where the landmarks put control point ``name`` (u, v)."""
        return dict(self.template_points)[name]


#: The geometry as measured on the dev photos.
MOUTH_GEOMETRY = MouthGeometry()


@dataclass(frozen=True)
class MouthPrior:
    """Where a face's landmarks put its mouth (frame pixels): the detected corners, the nose
    tip and the head's roll, and the frame <-> mouth coordinate maps (u along the mouth, v
    down across it, in units of the corners' distance ``width``)."""

    left: np.ndarray
    right: np.ndarray
    nose: np.ndarray
    roll: float
    #: The distance between the eyes (frame pixels): the face's size, which no expression
    #: changes (the detected corners' distance follows a smile or a pucker).
    eyes: float
    geometry: MouthGeometry = MOUTH_GEOMETRY
    #: Derived (__post_init__): the mouth's tilt (radians), the corners' distance (frame
    #: pixels, the mouth coordinates' unit) and their midpoint (the coordinates' origin).
    tilt: float = field(init=False)
    width: float = field(init=False)
    origin: np.ndarray = field(init=False)

    def deviation(self, points: dict) -> float:
        """How far the control points (name -> (x, y), frame pixels) lie from where the face
        puts them: the mean distance to the geometry's template points, in its spreads."""
        mouth = self._mouth_points(points)
        total = 0.0
        for name, (tu, tv) in self.geometry.template_points:
            u, v = mouth[name]
            total += math.hypot(u - tu, v - tv)
        return total / (len(self.geometry.template_points) * self.geometry.template_spread)

    def turn(self, points: dict) -> float:
        """How far (degrees, either way) the line through the control points' corners turns
        from the mouth's line (the eyes' roll and the detected corners' line)."""
        (lx, ly), (rx, ry) = points["corner_left"], points["corner_right"]
        u, v = self.to_mouth((lx, rx), (ly, ry))
        return abs(math.degrees(math.atan2(v[1] - v[0], u[1] - u[0])))

    def template(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The template's outer curves at n abscissae from the left detected corner to the right
        one (mouth coordinates u, upper v, lower v): parabolas through the corners and the outer
        middle points of the geometry's template points."""
        g = self.geometry
        corner, upper, lower = (
            g.template("corner_left")[1],
            g.template("outer_upper")[1],
            g.template("outer_lower")[1],
        )
        u = np.linspace(-0.5, 0.5, n)
        rise = 1.0 - np.square(2.0 * u)
        return u, corner + (upper - corner) * rise, corner + (lower - corner) * rise

    @classmethod
    def of(cls, face: Face, geometry: MouthGeometry = MOUTH_GEOMETRY) -> MouthPrior:
        return cls.from_landmarks(face.landmarks, geometry)

    @classmethod
    def from_landmarks(cls, landmarks, geometry: MouthGeometry = MOUTH_GEOMETRY) -> MouthPrior:
        """The prior of five landmarks ((5, 2) frame pixels, in LANDMARKS order)."""
        p = np.asarray(landmarks, float)
        (el, er, nose, a, b) = p
        if a[0] > b[0]:  # a face upside down or mirrored by the detector: keep image left first
            a, b = b, a
        return cls(a, b, nose, eyes_roll(p), max(1.0, float(np.hypot(*(er - el)))), geometry)

    def __post_init__(self):
        # The maps' constants, computed once: the checks run on every frame.
        d = self.right - self.left
        corner_roll = math.atan2(d[1], d[0])
        # Along the mouth: the eyes' roll and the corners' line averaged (either alone is noisier).
        tilt = math.atan2(
            math.sin(corner_roll) + math.sin(self.roll), math.cos(corner_roll) + math.cos(self.roll)
        )
        object.__setattr__(self, "tilt", tilt)
        object.__setattr__(self, "width", float(max(1.0, math.hypot(d[0], d[1]))))
        object.__setattr__(self, "origin", 0.5 * (self.left + self.right))

    def to_mouth(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Frame pixels -> mouth coordinates (u, v)."""
        c, s, k = math.cos(self.tilt), math.sin(self.tilt), 1.0 / self.width
        dx, dy = np.asarray(x, float) - self.origin[0], np.asarray(y, float) - self.origin[1]
        return (dx * c + dy * s) * k, (dy * c - dx * s) * k

    def to_frame(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        """Mouth coordinates -> frame pixels."""
        c, s = math.cos(self.tilt), math.sin(self.tilt)
        u, v = np.asarray(u, float) * self.width, np.asarray(v, float) * self.width
        return self.origin[0] + u * c - v * s, self.origin[1] + u * s + v * c

    def _mouth_points(self, points: dict) -> dict[str, tuple[float, float]]:
        """Control points (name -> (x, y), frame pixels) in mouth coordinates, in one pass."""
        names = list(points)
        xy = np.array([points[n] for n in names], float)
        u, v = self.to_mouth(xy[:, 0], xy[:, 1])
        return dict(zip(names, zip(u.tolist(), v.tolist(), strict=True), strict=True))

    @property
    def nose_u(self) -> float:
        return float(self.to_mouth(*self.nose)[0])

    @property
    def nose_v(self) -> float:
        return float(self.to_mouth(*self.nose)[1])

    @property
    def top_v(self) -> float:
        """The search's upper edge across the mouth: under the nose, at most ``search_above`` up."""
        return max(-self.geometry.search_above, self.nose_v + self.geometry.nose_gap)

    def search_extent(self) -> tuple[float, float, float, float]:
        """The search area in mouth coordinates: u0, v0, u1, v1."""
        s = 0.5 + self.geometry.search_side
        return -s, self.top_v, s, self.geometry.search_below

    def search_centre_and_size(self) -> tuple[np.ndarray, tuple[float, float]]:
        """The search area as a turned rectangle: its centre (frame pixels) and its width and
        height along and across the mouth (frame pixels)."""
        u0, v0, u1, v1 = self.search_extent()
        cx, cy = self.to_frame(0.5 * (u0 + u1), 0.5 * (v0 + v1))
        return np.array([float(cx), float(cy)]), ((u1 - u0) * self.width, (v1 - v0) * self.width)

    def search_box(self, frame_shape: tuple[int, ...]) -> Box:
        """The search area's upright bounding box, clipped to the frame."""
        u0, v0, u1, v1 = self.search_extent()
        xs, ys = self.to_frame([u0, u1, u1, u0], [v0, v0, v1, v1])
        box = (int(math.floor(xs.min())), int(math.floor(ys.min())))
        box += (int(math.ceil(xs.max())) - box[0] + 1, int(math.ceil(ys.max())) - box[1] + 1)
        return clip_box(box, frame_shape) or (0, 0, frame_shape[1], frame_shape[0])

    def disagreement(self, points: dict) -> str | None:
        """Why the control points (name -> (x, y), frame pixels) are not this face's mouth,
        or None when they agree with it."""
        g = self.geometry
        mouth = self._mouth_points(points)
        (lu, lv), (ru, rv) = mouth["corner_left"], mouth["corner_right"]
        uv, lowv = mouth["outer_upper"][1], mouth["outer_lower"][1]
        to_eyes = self.width / self.eyes
        width = math.hypot(ru - lu, rv - lv) * to_eyes
        if not g.width_range[0] <= width <= g.width_range[1]:
            return f"mouth {width:.2f} times as wide as the eyes are apart"
        cu, cv = 0.5 * (lu + ru), 0.25 * (lv + rv) + 0.25 * (uv + lowv)
        if abs(cu) > g.max_offset_u:
            return "mouth beside where the face's landmarks put it"
        if uv < self.nose_v:
            return "mouth above the nose"
        if not g.v_range[0] <= cv <= g.v_range[1] or uv > g.max_upper_v:
            return "mouth above or below where the face's landmarks put it"
        (u0, u1), (v0, v1) = g.corner_u, g.corner_v
        if not (u0 <= -lu <= u1 and u0 <= ru <= u1 and v0 <= lv <= v1 and v0 <= rv <= v1):
            return "a mouth corner far from the face's"
        if (lowv - uv) * to_eyes > g.max_height:
            return "mouth too tall for the face"
        return None


def mirrored_landmarks(landmarks: np.ndarray, width: int) -> np.ndarray:
    """Landmarks ((5, 2), LANDMARKS order) as on the frame mirrored left to right (``width``
    pixels wide): x mirrored, and in LANDMARKS order by the image's side again."""
    flipped = np.column_stack([width - 1 - landmarks[:, 0], landmarks[:, 1]])
    return flipped[[1, 0, 2, 4, 3]]


def mirrored_box(box, width: int):
    """An (x, y, w, h) box of a frame ``width`` pixels wide, on the frame mirrored left to right."""
    x, y, w, h = box
    return (width - x - w, y, w, h)


def clip_box(box: Box, frame_shape: tuple[int, ...]) -> Box | None:
    """``box`` clipped to the frame, or None when nothing of it is inside."""
    x, y, w, h = box
    fh, fw = frame_shape[:2]
    x0, y0 = max(0, x), max(0, y)
    x1, y1 = min(fw, x + w), min(fh, y + h)
    if x1 <= x0 or y1 <= y0:
        return None
    return (x0, y0, x1 - x0, y1 - y0)

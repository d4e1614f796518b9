"""Face framing: OpenCV's Haar frontal-face cascade, and the mouth search region.

The paper assumes an optimal framing of the face from a separate tool; without
one, the whole frame is the search area. The cascade ships inside the opencv
package, so nothing is downloaded.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

Box = tuple[int, int, int, int]  # x, y, w, h in frame pixels

#: Detection passes: the frame scaled down to at most this width, and the smallest face
#: looked for as a fraction of its shorter side. Coarse first (a face that fills a good
#: part of the frame, as a talking head does, is found there in a third of the time:
#: every dev clip, photo and render has a face of 0.4-0.6 of the frame's height, and
#: 0.35 instead of 0.25 finds the same boxes 0.5-3 ms sooner); the finer pass runs only
#: when the coarse one finds nothing (a small face in a wide shot).
DETECTION_PASSES = ((160, 0.35), (320, 0.15))
#: Re-detection near a known face scales it to about this width (pixels), and looks for
#: faces from 3/4 to 4/3 of it (the size a speaker's face keeps over the few seconds
#: between checks; each scale of the cascade costs about a millisecond).
RECHECK_WIDTH = 72
RECHECK_SIZES = (0.75, 1.33)
RECHECK_NEAR = (0.9, 1.12)
#: The first search over the whole frame steps the cascade's scale by this factor (half
#: the scales of the usual 1.1), then a re-check near what it found sets the box at finer
#: steps: 10-15 -> 8-10 ms per shot, the same boxes to a few pixels.
COARSE_STEP = 1.2


#: Of OpenCV's frontal-face Haar cascades, the one with tree-shaped stages: measured against
#: the default one on every dev clip, photo and render, it finds the same faces 1.7 times as
#: fast (4.3-4.7 against 7.2-8.3 ms for a first search on GRID) and also the side-lit render's
#: face, which the default misses; medians on the dev clips and photos equal or within 0.03 %.
CASCADE = "haarcascade_frontalface_alt2.xml"


@lru_cache(maxsize=1)
def _cascade() -> cv2.CascadeClassifier:
    path = cv2.data.haarcascades + CASCADE
    cascade = cv2.CascadeClassifier(path)
    if cascade.empty():
        raise RuntimeError(f"OpenCV's face cascade could not be loaded from {path}")
    return cascade


def _detect(grey: np.ndarray, min_side: int, max_side: int | None = None, step: float = 1.1) -> list:
    grey = cv2.equalizeHist(grey)
    kwargs = {"maxSize": (max_side, max_side)} if max_side else {}
    faces = _cascade().detectMultiScale(
        grey, scaleFactor=step, minNeighbors=4, minSize=(min_side, min_side), **kwargs
    )
    return list(faces)


def detect_face(bgr: np.ndarray, previous: Box | None = None) -> Box | None:
    """The frontal face in a BGR frame as (x, y, w, h), or None.

    With no ``previous`` face, the largest one in the whole frame. Otherwise the
    speaker is assumed to stay in front of the camera: the search runs near
    ``previous`` only, at a resolution where the face is about ``RECHECK_WIDTH``
    pixels wide (a few milliseconds), and returns the detection that overlaps it
    most, or ``previous`` itself when none does (a false detection is ignored).
    """
    h, w = bgr.shape[:2]
    if previous is None:
        for width, smallest in DETECTION_PASSES:
            scale = min(1.0, width / float(w))
            found = _detect_in(bgr, 0, 0, scale, max(24, int(smallest * scale * min(h, w))), step=COARSE_STEP)
            if found:
                # Found with coarse scale steps: its size is known to a step; the re-check's
                # finer steps near it give the box.
                return detect_face(bgr, max(found, key=lambda b: b[2] * b[3]))
            if width >= w:
                break
        return None
    px, py, pw, ph = previous
    x0, y0 = max(0, px - pw // 2), max(0, py - ph // 2)
    crop = bgr[y0 : min(h, py + ph + ph // 2), x0 : min(w, px + pw + pw // 2)]
    scale = min(1.0, RECHECK_WIDTH / float(pw))
    side = RECHECK_WIDTH if scale < 1.0 else pw
    # Most re-checks find the face at the size it had: those few scales first, the whole
    # range only when they find nothing.
    for low, high in (RECHECK_NEAR, RECHECK_SIZES):
        boxes = _detect_in(crop, x0, y0, scale, int(low * side), int(high * side))
        if boxes:
            best = max(boxes, key=lambda b: overlap(b, previous))
            if overlap(best, previous) > 0.3:
                return best
    return previous


def _detect_in(
    crop: np.ndarray, x0: int, y0: int, scale: float, min_side: int, max_side=None, step: float = 1.1
) -> list[Box]:
    """Faces in ``crop`` (which sits at x0, y0 in the frame) searched at ``scale``, from
    ``min_side`` to ``max_side`` pixels at that scale, as frame boxes."""
    grey = cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY)
    if scale < 1.0:
        size = (max(1, round(crop.shape[1] * scale)), max(1, round(crop.shape[0] * scale)))
        grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
    return [
        (round(x / scale) + x0, round(y / scale) + y0, round(fw / scale), round(fh / scale))
        for x, y, fw, fh in _detect(grey, min_side, max_side, step)
    ]


def overlap(a: Box, b: Box) -> float:
    """Intersection over union of two (x, y, w, h) boxes."""
    ix = max(0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
    iy = max(0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / float(a[2] * a[3] + b[2] * b[3] - inter)


def mouth_search_region(face: Box, frame_shape: tuple[int, ...]) -> Box:
    """The part of the face box where the mouth is: its lower part, clipped to the frame.

    The cascade's box runs from the eyebrows to about the chin, with the mouth
    around 75-85 % of its height.
    """
    x, y, w, h = face
    fh, fw = frame_shape[:2]
    x0 = max(0, round(x + 0.18 * w))
    x1 = min(fw, round(x + 0.82 * w))
    y0 = max(0, round(y + 0.66 * h))
    y1 = min(fh, round(y + 1.0 * h))
    return (x0, y0, max(1, x1 - x0), max(1, y1 - y0))


def clip_box(box: Box, frame_shape: tuple[int, ...]) -> Box | None:
    """``box`` clipped to the frame, or None when nothing of it is inside."""
    x, y, w, h = box
    fh, fw = frame_shape[:2]
    x0, y0 = max(0, x), max(0, y)
    x1, y1 = min(fw, x + w), min(fh, y + h)
    if x1 <= x0 or y1 <= y0:
        return None
    return (x0, y0, x1 - x0, y1 - y0)

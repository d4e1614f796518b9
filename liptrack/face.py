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

#: Frames are scaled down to at most this width for detection (speed).
DETECTION_WIDTH = 320


@lru_cache(maxsize=1)
def _cascade() -> cv2.CascadeClassifier:
    path = cv2.data.haarcascades + "haarcascade_frontalface_default.xml"
    cascade = cv2.CascadeClassifier(path)
    if cascade.empty():
        raise RuntimeError(f"OpenCV's face cascade could not be loaded from {path}")
    return cascade


def detect_face(bgr: np.ndarray, previous: Box | None = None) -> Box | None:
    """The frontal face in a BGR frame as (x, y, w, h), or None.

    With no ``previous`` face, the largest one. Otherwise the speaker is assumed to
    stay in front of the camera: the detection that overlaps ``previous`` most, or
    ``previous`` itself when none does (a false detection elsewhere is ignored).
    """
    h, w = bgr.shape[:2]
    scale = min(1.0, DETECTION_WIDTH / float(w))
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    if scale < 1.0:
        grey = cv2.resize(grey, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)
    grey = cv2.equalizeHist(grey)
    min_side = max(24, int(0.15 * min(grey.shape)))
    faces = _cascade().detectMultiScale(grey, scaleFactor=1.1, minNeighbors=4, minSize=(min_side, min_side))
    if len(faces) == 0:
        return None
    boxes = [
        (round(x / scale), round(y / scale), round(fw / scale), round(fh / scale)) for x, y, fw, fh in faces
    ]
    if previous is None:
        return max(boxes, key=lambda b: b[2] * b[3])
    best = max(boxes, key=lambda b: overlap(b, previous))
    return best if overlap(best, previous) > 0.3 else previous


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

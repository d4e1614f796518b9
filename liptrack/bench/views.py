"""The corpus seen otherwise: a picture turned about its middle, as a head rolled further than
the footage's own (the corpus benchmark's ``--turned``, the tilted-head tests)."""

from __future__ import annotations

import cv2
import numpy as np


def turned(
    image: np.ndarray, degrees: float, border: int = cv2.BORDER_CONSTANT
) -> tuple[np.ndarray, np.ndarray]:
    """``image`` turned by ``degrees`` (counter-clockwise as seen) about its middle on a canvas
    that holds all of it (``border`` beyond it: black by default), and the 2x3 map of its
    pixels into the turned one."""
    h, w = image.shape[:2]
    m = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), degrees, 1.0)
    c, s = abs(m[0, 0]), abs(m[0, 1])
    size = (int(round(h * s + w * c)), int(round(h * c + w * s)))
    m[:, 2] += ((size[0] - w) / 2, (size[1] - h) / 2)
    return cv2.warpAffine(image, m, size, flags=cv2.INTER_LINEAR, borderMode=border), m

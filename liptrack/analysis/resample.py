"""Reducing an image by halving it: 2 x 2 means, OpenCV's fast path for an exact halving.

A large reduction made of halvings is anti-aliased as OpenCV's general area resampling is, at
a fraction of its cost, and unlike a bilinear warp, which skips the pixels between its
samples (on HD footage reduced five times, their noise and texture then alias into the hue).
"""

from __future__ import annotations

import cv2
import numpy as np


def halve(image: np.ndarray, times: int) -> np.ndarray:
    """``image`` halved ``times`` times. An odd last row or column is left out at each
    halving (OpenCV halves an odd side by its general area resampling, ten times dearer):
    halved pixel (i, j) is the mean of pixels 2i..2i+1, 2j..2j+1, which keeps the maps
    between the two images exact; ``times`` halvings cover (side >> times) << times of a side."""
    for _ in range(times):
        h, w = image.shape[:2]
        image = cv2.resize(image[: h & ~1, : w & ~1], (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    return image


def halvings_below(scale: float) -> int:
    """How many halvings a reduction by ``scale`` starts with, leaving a factor in (0.5, 1]."""
    k = 0
    while scale * 2 ** (k + 1) <= 1.0:
        k += 1
    return k

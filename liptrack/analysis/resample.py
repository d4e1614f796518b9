"""Reducing an image by halving it: 2 x 2 means, OpenCV's fast path for an exact halving.

A large reduction made of halvings is anti-aliased as OpenCV's general area resampling is, at
a fraction of its cost, and unlike a bilinear warp, which skips the pixels between its
samples (on HD footage reduced five times, their noise and texture then alias into the hue).
The tracker's region of interest turned level with the head is warped so (turned_region).
"""

from __future__ import annotations

import math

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


def turned_region(
    bgr: np.ndarray,
    scale: float,
    tilt: float,
    centre: tuple[float, float],
    extent: tuple[float, float],
):
    """The region of interest turned by ``tilt`` (radians) to bring the mouth level, at the
    working scale: ``extent`` (frame pixels, along and across the mouth) about ``centre``.
    Returns the image (warped in one OpenCV call, as the level region is cropped and
    resized) and the maps between frame and working pixels."""
    cx, cy = centre
    size = (max(8, round(extent[0] * scale)), max(8, round(extent[1] * scale)))
    cu, cv = 0.5 * (size[0] - 1), 0.5 * (size[1] - 1)
    # The centre on the frame's pixel grid as the region's centre sits on its own: turned
    # by a small angle the region then resamples the frame no more than it must.
    cx, cy = round(cx - cu) + cu, round(cy - cv) + cv
    c, s = math.cos(tilt), math.sin(tilt)
    # frame -> work: turn by -tilt about the mouth's centre, scale, centre in the region.
    a, b = scale * c, scale * s
    matrix = np.array([[a, b, cu - a * cx - b * cy], [-b, a, cv + b * cx - a * cy]])
    times = halvings_below(scale)
    if times:
        # A bilinear warp reducing more than twice skips pixels (their noise aliases into the
        # hue): the part of the frame the region covers is halved first, then warped.
        unit = 1 << times
        outline = np.float32([[[0, 0], [size[0], 0], [0, size[1]], size]])
        corners = cv2.transform(outline, cv2.invertAffineTransform(matrix))[0]
        (sx0, sy0), (sx1, sy1) = corners.min(axis=0) - 2 * unit, corners.max(axis=0) + 2 * unit
        sx0, sy0 = max(0, int(sx0)), max(0, int(sy0))
        source = bgr[sy0 : max(sy0, int(sy1)), sx0 : max(sx0, int(sx1))]
        while times and min(source.shape[:2]) >> times < 2:  # a region run off the frame
            times -= 1
        unit = 1 << times
        source = halve(source, times)
        # Halved pixel u -> frame pixel unit * u + x0 + (unit - 1) / 2.
        half_px = 0.5 * (unit - 1)
        from_halved = np.array([[unit, 0.0, sx0 + half_px], [0.0, unit, sy0 + half_px], [0.0, 0.0, 1.0]])
        warp = matrix @ from_halved
    else:
        source, warp = bgr, matrix
    image = cv2.warpAffine(source, warp, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def to_work(x, y):
        x, y = np.asarray(x) - cx, np.asarray(y) - cy
        return cu + a * x + b * y, cv - b * x + a * y

    def to_frame(u, v):
        u, v = (np.asarray(u) - cu) / scale, (np.asarray(v) - cv) / scale
        return cx + c * u - s * v, cy + s * u + c * v

    return image, to_frame, to_work

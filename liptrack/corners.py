"""Lip corners: from the lip map, extended along the dark line between the lips.

Lip hue fades toward the corners, so the lip class stops short of them; the
line where the lips meet stays darker than the skin above and below it right
to the corner. Each corner found in the lip map is pushed outward along that
luminance valley for as long as it is clearly darker than its surroundings.
"""

from __future__ import annotations

import cv2
import numpy as np


def extend_corner(
    luminance: np.ndarray,
    corner: tuple[float, float],
    direction: int,
    max_steps: int,
    half_gap: int = 2,
    min_depth: float = 4.0,
) -> tuple[float, float]:
    """Follow the valley from ``corner`` one column at a time (``direction`` -1 left, +1 right).

    A column continues the line when its darkest pixel within one row of the
    previous one is at least ``min_depth`` luminance levels darker than both the
    pixels ``half_gap + 1`` rows above and below. Returns the last such point.
    """
    h, w = luminance.shape
    x, y = int(round(corner[0])), int(round(corner[1]))
    best = (float(corner[0]), float(corner[1]))
    d = half_gap + 1
    for _ in range(max_steps):
        x += direction
        if x < 0 or x >= w or y - 1 - d < 0 or y + 1 + d >= h:
            break
        column = luminance[y - 1 : y + 2, x]
        y = y - 1 + int(np.argmin(column))
        depth = min(luminance[y - d, x], luminance[y + d, x]) - luminance[y, x]
        if depth < min_depth:
            break
        best = (float(x), float(y))
    return best


def refine_corners(
    luminance: np.ndarray,
    left: tuple[float, float],
    right: tuple[float, float],
    max_extension: float = 0.2,
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Both corners pushed outward by at most ``max_extension`` of the mouth width."""
    smooth = cv2.GaussianBlur(luminance, (0, 0), 0.8)
    width = right[0] - left[0]
    steps = max(1, int(round(max_extension * width)))
    half_gap = max(1, int(round(0.04 * width)))
    return (
        extend_corner(smooth, left, -1, steps, half_gap),
        extend_corner(smooth, right, +1, steps, half_gap),
    )

"""A small software renderer for previews: the posed rig as a shaded picture.

Painter's algorithm with OpenCV polygon fills: faces turned away from the camera
are dropped, the rest drawn far to near with Lambert shading of their vertex
colours. Enough to see a pose next to the footage; not a substitute for Blender.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..model.camera import PinholeCamera

LIGHT = np.array([-0.35, -0.8, 0.5])  # toward the light: front, a little left and above
AMBIENT = 0.35


def render(
    points: np.ndarray,
    triangles: np.ndarray,
    colours: np.ndarray,
    camera: PinholeCamera,
    background=(40, 40, 40),
) -> np.ndarray:
    """BGR uint8 image of the triangles (T, 3) of ``points`` (N, 3) with vertex ``colours`` (N, 3)."""
    img = np.empty((camera.height, camera.width, 3), np.uint8)
    img[:] = background
    pix, depth = camera.project(points)
    tri = triangles
    a, b, c = points[tri[:, 0]], points[tri[:, 1]], points[tri[:, 2]]
    normal = np.cross(b - a, c - a)
    length = np.linalg.norm(normal, axis=1)
    ok = length > 0
    normal[ok] /= length[ok, None]
    centre = (a + b + c) / 3.0
    facing = np.einsum("ij,ij->i", normal, camera.position - centre) > 0
    visible = ok & facing & (depth[tri].min(axis=1) > 0)
    light = LIGHT / np.linalg.norm(LIGHT)
    shade = AMBIENT + (1 - AMBIENT) * np.clip(normal @ light, 0, 1)
    colour = colours[tri].mean(axis=1) * shade[:, None]
    # Linear to display (gamma 2.2), RGB to BGR.
    bgr = (255 * np.clip(colour, 0, 1) ** (1 / 2.2))[:, ::-1].astype(np.uint8)
    order = np.flatnonzero(visible)
    order = order[np.argsort(-depth[tri[order]].mean(axis=1))]
    polys = np.round(pix[tri] * 16).astype(np.int32)
    for i in order:
        cv2.fillConvexPoly(img, polys[i], bgr[i].tolist(), cv2.LINE_AA, 4)
    return img

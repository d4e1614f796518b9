"""A pinhole camera: projection of 3-D points to image pixels (x right, y down).

The same convention as the track files: pixel coordinates of the image, 0-based,
with pixel centres at integers. The camera looks along its forward axis; its
image x axis is the world's "right" seen from the camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class PinholeCamera:
    width: int
    height: int
    focal: float  # pixels
    position: np.ndarray  # (3,) world
    rotation: np.ndarray  # (3, 3): rows are the camera's right, down and forward axes in world

    @classmethod
    def looking_at(cls, position, target, up=(0.0, 0.0, 1.0), width=640, height=480, focal=1000.0):
        position = np.asarray(position, float)
        forward = np.asarray(target, float) - position
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, np.asarray(up, float))
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        return cls(width, height, float(focal), position, np.stack([right, down, forward]))

    @property
    def centre(self) -> np.ndarray:
        return np.array([(self.width - 1) / 2.0, (self.height - 1) / 2.0])

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        return (np.asarray(points, float) - self.position) @ self.rotation.T

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N, 2) and depths (N,) of world points (N, 3)."""
        cam = self.to_camera(points)
        depth = cam[:, 2]
        return self.focal * cam[:, :2] / depth[:, None] + self.centre, depth

    def rays(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World ray origins and unit directions (N, 3) through image pixels (N, 2)."""
        p = (np.asarray(pixels, float) - self.centre) / self.focal
        d = np.column_stack([p, np.ones(len(p))]) @ self.rotation
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return np.broadcast_to(self.position, d.shape).copy(), d


def front_camera(rig_points: np.ndarray, width=640, height=480, distance=0.6, focal=None) -> PinholeCamera:
    """A camera in front of a face that looks toward -Y (so it stands at -Y and looks +Y),
    aimed at the middle of the points, with the subject's left on the image's right."""
    lo, hi = rig_points.min(axis=0), rig_points.max(axis=0)
    target = 0.5 * (lo + hi)
    position = target + np.array([0.0, -distance, 0.0])
    if focal is None:
        focal = 0.9 * height * distance / (hi[2] - lo[2])
    return PinholeCamera.looking_at(position, target, width=width, height=height, focal=focal)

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


#: The default focal length of an aligned camera, in image widths: a normal lens (50 mm
#: on 35 mm film, 40 degrees across). The footage does not say; for a face filmed
#: frontally it only sets how strong the perspective is.
NORMAL_FOCAL = 50.0 / 36.0


def _frontal(params, depth, width, height, focal, mirrored) -> PinholeCamera:
    """A camera at (x, depth - distance, z) looking along +Y, rolled by ``roll``."""
    x, z, distance, roll = params
    position = np.array([x, depth - distance, z])
    up = (np.sin(roll), 0.0, np.cos(roll))
    camera = PinholeCamera.looking_at(position, position + (0.0, 1.0, 0.0), up, width, height, focal)
    if mirrored:  # selfie footage: the face's left on the image's left
        camera.rotation = camera.rotation * np.array([[-1.0], [1.0], [1.0]])
    return camera


def align_camera(
    model_points: np.ndarray,
    image_points: np.ndarray,
    width: int,
    height: int,
    mirrored: bool = False,
    focal: float | None = None,
) -> tuple[PinholeCamera, float]:
    """The camera in front of the rig that projects ``model_points`` (N, 3) onto
    ``image_points`` (N, 2): position (distance and sideways), and roll about its axis;
    the focal length is given (pixels) or NORMAL_FOCAL. Returns the camera and the RMS
    residual in pixels.

    Solved in closed form for the image-plane similarity (scale = focal / distance),
    then refined by Gauss-Newton for the perspective."""
    model = np.asarray(model_points, float)
    image = np.asarray(image_points, float)
    focal = float(focal or NORMAL_FOCAL * width)
    depth = float(model[:, 1].mean())
    sign = -1.0 if mirrored else 1.0
    flat = np.stack([sign * model[:, 0], -model[:, 2]], axis=1)
    a, b = flat - flat.mean(axis=0), image - image.mean(axis=0)
    # Least-squares similarity b = s R a (Umeyama in 2-D, complex form).
    za, zb = a[:, 0] + 1j * a[:, 1], b[:, 0] + 1j * b[:, 1]
    k = np.vdot(za, zb) / np.vdot(za, za)
    scale, angle = abs(k), float(np.angle(k))
    centre = np.array([(width - 1) / 2.0, (height - 1) / 2.0])
    # The model point that lands on the image centre is straight ahead of the camera.
    d = (centre - image.mean(axis=0)) / scale
    c, s = np.cos(-angle), np.sin(-angle)
    ahead = flat.mean(axis=0) + np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])
    params = np.array([sign * ahead[0], -ahead[1], focal / scale, -sign * angle])

    def residual(p):
        pix, _ = _frontal(p, depth, width, height, focal, mirrored).project(model)
        return (pix - image).ravel()

    for _ in range(6):
        r = residual(params)
        steps = np.array([1e-5, 1e-5, 1e-4, 1e-5])
        jac = np.stack(
            [(residual(params + np.eye(4)[i] * steps[i]) - r) / steps[i] for i in range(4)], axis=1
        )
        delta = np.linalg.lstsq(jac, -r, rcond=None)[0]
        params = params + delta
        if np.abs(delta[:2]).max() < 1e-7 and abs(delta[2]) < 1e-6:
            break
    rms = float(np.sqrt(np.mean(residual(params).reshape(-1, 2) ** 2, axis=0).sum()))
    return _frontal(params, depth, width, height, focal, mirrored), rms

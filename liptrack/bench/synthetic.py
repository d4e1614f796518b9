"""Synthetic footage with exact ground truth: the bpy-free half of the test bench.

A FAP sequence (a neutral start, then visemes) drives the default rig; the
renderer (scripts/render_synthetic.py, Cycles through bpy) films it under a
chosen condition, and this module computes what the footage must show: per frame
the six control points (the rig's feature points 8.4, 8.3, 8.1, 8.2, 2.2, 2.3
projected through the render camera, occlusion checked by a ray cast), the FAPs
and the weights, in the ``liptrack.track/1`` layout.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..analysis.tracker import FEATURE_POINTS
from ..io.trackfile import track_document
from ..model.camera import PinholeCamera, front_camera
from ..model.faps import FAP_NUMBERS
from ..model.retarget import load_mapping
from ..model.rig import Rig
from ..names import POINT_NAMES

WIDTH, HEIGHT, FPS = 360, 288, 25.0


def _viseme(jaw=0.0, upper=0.0, press=0.0, stretch=0.0, raise_corners=0.0, protrude=0.0) -> dict[int, float]:
    """A mouth shape in FAPU, in the tracker's own terms (the jaw shows in FAPs 3, 5 and 52;
    the outer corners in 53/6, 54/7, 59/12, 60/13). ``press``: lips pressed together, the
    outer contours come in (thinner lips) while the inner ones stay touching."""
    f = {n: 0.0 for n in FAP_NUMBERS}
    f[3] = jaw
    f[5], f[52] = -jaw, -jaw + press
    f[4], f[51] = -upper, -upper + press
    f[53] = f[54] = f[6] = f[7] = stretch
    f[59] = f[60] = f[12] = f[13] = raise_corners
    f[16] = f[17] = protrude  # depth: the rig shows it, the tracker cannot measure it
    return f


#: Viseme targets (FAPU): open vowels, rounded [o]/[u], spread [i]/[e], closures on p/b/m.
VISEMES = {
    "neutral": _viseme(),
    "a": _viseme(jaw=420, upper=60, stretch=20),
    "e": _viseme(jaw=200, upper=30, stretch=120, raise_corners=40),
    "i": _viseme(jaw=90, upper=20, stretch=190, raise_corners=80),
    "o": _viseme(jaw=260, upper=40, stretch=-150, protrude=200),
    "u": _viseme(jaw=110, upper=10, stretch=-230, protrude=320),
    "m": _viseme(press=40, stretch=-20),
}

#: The default sentence: "ma pi bo mu pe ba", after a closed-mouth start.
SENTENCE = ("m", "a", "p", "i", "b", "o", "m", "u", "p", "e", "b", "a", "m")


@dataclass(frozen=True)
class Condition:
    """How a clip is filmed. Every switch can be combined with the others."""

    name: str = "clean"
    lamp_switch: bool = False  # a second lamp switched on halfway through
    side_light: bool = False  # the key light from the side, little fill
    specular_lips: bool = False  # wet, glossy lips with highlights
    head_motion: bool = False  # small translation and rotation of the head
    noise: float = 0.0  # camera noise, standard deviation in levels
    jpeg_quality: int = 0  # > 0: each frame goes through JPEG at this quality (compression)
    tone: str = "medium"  # skin and lip tones: "light", "medium", "dark"


CONDITIONS = {
    "clean": Condition(),
    "lamp_switch": Condition("lamp_switch", lamp_switch=True),
    "side_light": Condition("side_light", side_light=True),
    "specular": Condition("specular", specular_lips=True),
    "head_motion": Condition("head_motion", head_motion=True),
    "noisy": Condition("noisy", noise=4.0, jpeg_quality=40),
    "light_tone": Condition("light_tone", tone="light"),
    "dark_tone": Condition("dark_tone", tone="dark"),
}

#: Skin and lip base colours (linear RGB) for each tone.
TONES = {
    "light": ((0.86, 0.64, 0.54), (0.70, 0.30, 0.32)),
    "medium": ((0.74, 0.50, 0.38), (0.55, 0.21, 0.21)),
    "dark": ((0.36, 0.22, 0.15), (0.25, 0.10, 0.09)),
}


def viseme_sequence(
    sentence=SENTENCE, neutral_frames: int = 12, transition: int = 4, hold: int = 3, fps: float = FPS
) -> tuple[np.ndarray, list[str]]:
    """FAP values per frame (F, len(FAP_NUMBERS) + 2 depth FAPs) and the viseme label of each.

    Closures (p, b, m) and vowels alternate with eased transitions; the clip starts
    on the closed, neutral mouth as the paper requires.
    """
    numbers = sequence_numbers()
    keys = [VISEMES["m" if s in "pbm" else s] for s in sentence]
    labels = ["neutral"] * neutral_frames
    frames = [np.array([VISEMES["neutral"][n] for n in numbers])] * neutral_frames
    previous = np.array([VISEMES["neutral"][n] for n in numbers])
    for symbol, target in zip(sentence, keys, strict=True):
        goal = np.array([target[n] for n in numbers])
        for k in range(1, transition + 1):
            t = 0.5 - 0.5 * np.cos(np.pi * k / transition)
            frames.append(previous + (goal - previous) * t)
            labels.append(symbol)
        frames += [goal] * hold
        labels += [symbol] * hold
        previous = goal
    return np.array(frames), labels


def sequence_numbers() -> list[int]:
    """The FAPs of a sequence's columns: the tracker's, then the lips' depth (16, 17)."""
    return list(FAP_NUMBERS) + [16, 17]


def head_transform(frame: int, condition: Condition) -> np.ndarray:
    """4x4 world transform of the head in ``frame``: identity, or a slow sway of a few
    millimetres and degrees (none during the neutral start, so calibration is clean)."""
    m = np.eye(4)
    if not condition.head_motion or frame < 12:
        return m
    t = (frame - 12) / FPS
    yaw, roll = (
        np.radians(4.0 * np.sin(2 * np.pi * 0.4 * t)),
        np.radians(3.0 * np.sin(2 * np.pi * 0.3 * t + 1)),
    )
    cz, sz = np.cos(yaw), np.sin(yaw)
    cy, sy = np.cos(roll), np.sin(roll)
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    m[:3, :3] = rz @ ry
    m[:3, 3] = [0.004 * np.sin(2 * np.pi * 0.5 * t), 0.0, 0.003 * np.sin(2 * np.pi * 0.35 * t)]
    return m


def render_camera(rig: Rig) -> PinholeCamera:
    """The camera of the synthetic clips: 360x288, the face about 150 pixels wide."""
    return front_camera(rig.points, WIDTH, HEIGHT, distance=0.62, focal=620.0)


@dataclass
class SyntheticClip:
    """A FAP sequence on the rig, ready to render, with its exact truth."""

    rig: Rig
    condition: Condition
    faps: np.ndarray  # (F, len(sequence_numbers()))
    labels: list[str]
    camera: PinholeCamera
    weights: list[dict[str, float]] = field(default_factory=list)

    @classmethod
    def build(
        cls,
        rig: Rig,
        condition: Condition = CONDITIONS["clean"],
        frames: int | None = None,
        sentence=SENTENCE,
    ) -> SyntheticClip:
        faps, labels = viseme_sequence(sentence)
        if frames is not None:
            faps, labels = faps[:frames], labels[:frames]
        table = load_mapping("default")
        weights = table.apply(faps, sequence_numbers())
        rows = [dict(zip(table.names, w, strict=True)) for w in weights.tolist()]
        return cls(rig, condition, faps, labels, render_camera(rig), rows)

    def posed_world(self, frame: int) -> np.ndarray:
        """World points (N, 3) of the rig in ``frame`` (shape keys, then the head's motion)."""
        local = self.rig.pose(self.weights[frame])
        m = head_transform(frame, self.condition)
        return local @ m[:3, :3].T + m[:3, 3]

    def truth(self, source: str) -> dict:
        """The exact answer in the ``liptrack.track/1`` layout (plus ``faps``, ``weights``,
        ``viseme`` and ``occluded`` per frame)."""
        import trimesh

        # Only what can hide a mouth point is ray-cast: the faces within 6 cm of the mouth
        # (lips, teeth, cheeks, nose), a tenth of the mesh.
        triangles = self.rig.triangles()
        mouth = self.rig.feature("2.2")
        near = np.linalg.norm(self.rig.points - mouth, axis=1) < 0.06
        triangles = triangles[near[triangles].all(axis=1)]
        frames = []
        numbers = sequence_numbers()
        for i in range(len(self.faps)):
            world = self.posed_world(i)
            ids = [self.rig.feature_points[FEATURE_POINTS[n]] for n in POINT_NAMES]
            pix, depth = self.camera.project(world[ids])
            # Occlusion: a ray from the camera to the point meets the mesh well before it.
            mesh = trimesh.Trimesh(world, triangles, process=False)
            origins = np.broadcast_to(self.camera.position, (len(ids), 3))
            directions = world[ids] - origins
            distance = np.linalg.norm(directions, axis=1)
            hits, rays, _ = mesh.ray.intersects_location(
                origins, directions / distance[:, None], multiple_hits=False
            )
            occluded = []
            for r, h in zip(rays, hits, strict=True):
                if np.linalg.norm(h - origins[r]) < distance[r] - 0.0015:
                    occluded.append(POINT_NAMES[r])
            frames.append(
                {
                    "frame": i,
                    "time": round(i / FPS, 6),
                    "status": "tracked",
                    "points": {
                        n: [round(float(x), 3), round(float(y), 3)]
                        for n, (x, y) in zip(POINT_NAMES, pix, strict=True)
                    },
                    "faps": {str(n): int(round(v)) for n, v in zip(numbers, self.faps[i], strict=True)},
                    "weights": {k: round(v, 5) for k, v in self.weights[i].items() if v},
                    "viseme": self.labels[i],
                    "occluded": occluded,
                }
            )
        return track_document(
            source,
            self.camera.width,
            self.camera.height,
            FPS,
            frames,
            condition=self.condition.__dict__,
            generator="liptrack synthetic bench",
        )


def degrade(image: np.ndarray, condition: Condition, frame: int) -> np.ndarray:
    """Camera noise and compression, deterministic per frame."""
    import cv2

    out = image
    if condition.noise > 0:
        rng = np.random.default_rng(1000 + frame)
        out = np.clip(out.astype(np.float32) + rng.normal(0, condition.noise, out.shape), 0, 255).astype(
            np.uint8
        )
    if condition.jpeg_quality > 0:
        ok, data = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(condition.jpeg_quality)])
        out = cv2.imdecode(data, cv2.IMREAD_COLOR)
    return out


#: Failures injected into rendered clips for the feedback loop's benchmark, each from the
#: first frame after the neutral start (or over a short span), placed from the truth.
FAILURES = ("highlight", "beard", "teeth_gap", "occlusion")
#: Frames (first, last) of the short occlusion by a hand.
OCCLUSION_FRAMES = (40, 52)


def _blob(
    image: np.ndarray, centre, axes, colour_bgr, softness: float = 0.35, angle: float = 0.0
) -> np.ndarray:
    """``image`` with a soft-edged filled ellipse of ``colour_bgr`` painted over it."""
    import cv2

    h, w = image.shape[:2]
    mask = np.zeros((h, w), np.float32)
    cv2.ellipse(
        mask,
        (round(centre[0] * 16), round(centre[1] * 16)),
        (max(1, round(axes[0] * 16)), max(1, round(axes[1] * 16))),
        angle,
        0,
        360,
        1.0,
        -1,
        cv2.LINE_AA,
        4,
    )
    sigma = max(0.6, softness * min(axes))
    mask = cv2.GaussianBlur(mask, (0, 0), sigma)[..., None]
    out = image.astype(np.float32) * (1 - mask) + np.array(colour_bgr, np.float32) * mask
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def paint_highlight(image: np.ndarray, p: dict[str, np.ndarray]) -> np.ndarray:
    """A bright specular spot on the lower lip of the mouth whose six points are ``p``."""
    width = float(np.linalg.norm(p["corner_right"] - p["corner_left"]))
    mid_x = 0.5 * (p["corner_left"][0] + p["corner_right"][0])
    lower = p["outer_lower"][1] - p["inner_lower"][1]
    y = p["inner_lower"][1] + 0.45 * max(lower, 2.0)
    return _blob(image, (mid_x + 0.04 * width, y), (0.13 * width, max(1.2, 0.22 * lower)), (250, 250, 255))


def paint_teeth_gap(image: np.ndarray, p: dict[str, np.ndarray]) -> np.ndarray:
    """White teeth with a dark gap between the rows in the mouth's opening (``image`` as it
    is when the mouth is closed)."""
    top, bottom = p["inner_upper"][1], p["inner_lower"][1]
    gap = bottom - top
    if gap < 3.0:
        return image
    centre = (0.5 * (p["corner_left"][0] + p["corner_right"][0]), 0.5 * (top + bottom))
    half = 0.5 * (p["corner_right"][0] - p["corner_left"][0])
    out = _blob(image, centre, (0.55 * half, 0.42 * gap), (225, 235, 240), softness=0.15)
    return _blob(out, centre, (0.5 * half, max(0.8, 0.08 * gap)), (20, 20, 25), softness=0.2)


def inject_failure(
    image: np.ndarray, truth_frame: dict, failure: str, frame: int, neutral: int = 14
) -> np.ndarray:
    """``image`` with ``failure`` painted on the mouth where the truth says it is.

    * ``highlight``: a bright specular spot on the lower lip, as on wet lips;
    * ``beard``: a dark, beard-coloured patch against the image's right lip corner;
    * ``teeth_gap``: white teeth with a dark gap between the upper and lower rows in the
      open mouth;
    * ``occlusion``: a hand-coloured blob over the left part of the mouth, for a few frames.
    """
    if failure not in FAILURES:
        raise ValueError(f"unknown failure {failure!r} (known: {', '.join(FAILURES)})")
    if frame < neutral:
        return image
    p = {k: np.asarray(v, float) for k, v in truth_frame["points"].items()}
    width = float(np.linalg.norm(p["corner_right"] - p["corner_left"]))
    if failure == "highlight":
        return paint_highlight(image, p)
    if failure == "beard":
        corner = p["corner_right"]
        return _blob(
            image,
            (corner[0] + 0.06 * width, corner[1] + 0.02 * width),
            (0.1 * width, 0.09 * width),
            (38, 48, 62),
        )
    if failure == "teeth_gap":
        return paint_teeth_gap(image, p)
    first, last = OCCLUSION_FRAMES
    if not first <= frame <= last:
        return image
    corner = p["corner_left"]
    return _blob(
        image,
        (corner[0] - 0.05 * width, corner[1] + 0.05 * width),
        (0.28 * width, 0.2 * width),
        (120, 150, 205),
    )


#: The renderer: a script, not part of the package, as it runs bpy (in a process of its own).
RENDERER = Path(__file__).resolve().parents[2] / "scripts" / "render_synthetic.py"


def render(condition: str, out_dir: str | Path, samples: int = 12) -> None:
    """Film one condition into ``out_dir`` (``<condition>.mp4`` and its truth) with the
    checkout's renderer, in a Python process of its own (bpy costs 430 MB and is left there)."""
    if not RENDERER.exists():
        raise FileNotFoundError(f"{RENDERER}: the renderer comes with a checkout of liptrack, not a wheel")
    command = [sys.executable, str(RENDERER), "--condition", condition, "--out", str(out_dir)]
    subprocess.run([*command, "--samples", str(samples)], check=True)

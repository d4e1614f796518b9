"""The 3-D lip model of the feedback loop: where the animated rig puts the lip contours.

The rig's lips are a "lips" material. Its outer contour (the vermilion border) is
the chain of edges shared by a lip face and a skin face; its inner contour is the
chain of lip-face edges on the mesh's open boundary (the slit between the lips).
Each chain is split into an upper and a lower half by which side of it the lip lies
on, and posed with the shape keys' offsets at those vertices only, so evaluating
the model for a frame costs a small matrix product, not a pose of the whole mesh.

A rig without a lips material falls back to polylines through its MPEG-4 lip
feature points (8.x outer, 2.x inner).

Ray casting (:class:`MeshCaster`, or Blender's BVH tree through the same
:class:`RayCaster` interface) tells which part of the posed model is seen through
a pixel: the loop uses it to learn what is under a badly tracked point.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..errors import LiptrackError
from .retarget import Mapping, default_rig_mapping
from .rig import Rig

#: The four lip curves, in the order of LipModel.lines.
CURVES = ("outer_upper", "outer_lower", "inner_upper", "inner_lower")
#: Feature-point polylines (the face's right corner first) for rigs without a lips material.
FEATURE_CURVES = {
    "outer_upper": ("8.4", "8.6", "8.1", "8.5", "8.3"),
    "outer_lower": ("8.4", "8.8", "8.2", "8.7", "8.3"),
    "inner_upper": ("2.5", "2.7", "2.2", "2.6", "2.4"),
    "inner_lower": ("2.5", "2.9", "2.3", "2.8", "2.4"),
}


class ModelError(LiptrackError):
    """A rig the loop cannot use (no lips, no feature points)."""


def _edges(rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    """Every face edge as a sorted vertex pair (E, 2) and the face it belongs to (E,)."""
    counts = rig.face_counts.astype(np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    face = np.repeat(np.arange(len(counts)), counts)
    pos = np.arange(len(rig.face_indices)) - starts[face]
    nxt = starts[face] + (pos + 1) % counts[face]
    pairs = np.stack([rig.face_indices, rig.face_indices[nxt]], axis=1)
    return np.sort(pairs, axis=1), face


def _face_centres(rig: Rig) -> np.ndarray:
    counts = rig.face_counts.astype(np.int64)
    face = np.repeat(np.arange(len(counts)), counts)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, face, rig.points[rig.face_indices].astype(np.float64))
    return sums / counts[:, None]


def _material_lines(rig: Rig) -> dict[str, np.ndarray] | None:
    """Vertex indices of the four lip curves, each ordered along X (image left to right)."""
    lips = next((m for m in rig.materials if m.name.lower().startswith("lip")), None)
    if lips is None or len(lips.faces) == 0:
        return None
    is_lip = np.zeros(len(rig.face_counts), bool)
    is_lip[lips.faces] = True
    pairs, face = _edges(rig)
    key = pairs[:, 0] * (len(rig.points) + 1) + pairs[:, 1]
    order = np.argsort(key, kind="stable")
    key_s, face_s = key[order], face[order]
    unique, first, count = np.unique(key_s, return_index=True, return_counts=True)
    centres = _face_centres(rig)
    lip_count = np.add.reduceat(is_lip[face_s].astype(np.int64), first)
    a, b = np.divmod(unique, len(rig.points) + 1)
    # An open boundary of the lips is the slit: the copies of its vertices that the upper
    # lip's faces use are the upper lip's edge.
    slit = (count == 1) & (lip_count == 1)
    mid_z = 0.5 * (rig.points[a, 2] + rig.points[b, 2])
    upper = centres[face_s[first], 2] > mid_z
    inner_up = set(a[slit & upper]) | set(b[slit & upper])
    inner_lo = set(a[slit & ~upper]) | set(b[slit & ~upper])
    # A lip face next to a skin face: the vermilion border.
    border = (lip_count > 0) & (lip_count < count)
    outer = set(a[border]) | set(b[border])
    if len(outer) < 6 or len(inner_up) < 3 or len(inner_lo) < 3:
        return None
    # The border is split at the line through its two ends (the corners).
    v = np.array(sorted(outer), np.int64)
    p = rig.points[v]
    left, right = p[np.argmin(p[:, 0])], p[np.argmax(p[:, 0])]
    line_z = np.interp(p[:, 0], [left[0], right[0]], [left[2], right[2]])
    corners = [v[np.argmin(p[:, 0])], v[np.argmax(p[:, 0])]]
    outer_up = set(v[p[:, 2] >= line_z]) | set(corners)
    outer_lo = set(v[p[:, 2] < line_z]) | set(corners)
    lines = {}
    for name, verts in zip(CURVES, (outer_up, outer_lo, inner_up, inner_lo), strict=True):
        v = np.array(sorted(verts), np.int64)
        lines[name] = v[np.argsort(rig.points[v, 0], kind="stable")]
    return lines


def _feature_lines(rig: Rig) -> dict[str, np.ndarray]:
    missing = sorted({fp for c in FEATURE_CURVES.values() for fp in c} - set(rig.feature_points))
    if missing:
        raise ModelError(f"rig {rig.name!r} has no lips material and lacks feature points {missing}")
    return {name: np.array([rig.feature_points[fp] for fp in fps]) for name, fps in FEATURE_CURVES.items()}


#: Samples per curve, evenly spaced along X between its ends.
SAMPLES = 33
#: Width of the smoothing along X (metres): the border follows the mesh's grid in small
#: steps, which a curve through every vertex would show as a zigzag.
SMOOTHING = 0.001


def _sampler(x: np.ndarray, samples: int) -> np.ndarray:
    """(samples, V) averaging weights: Gaussian in X around each sample, ends exact."""
    at = np.linspace(x.min(), x.max(), samples)
    w = np.exp(-0.5 * ((at[:, None] - x[None, :]) / SMOOTHING) ** 2)
    w[0], w[-1] = 0.0, 0.0
    w[0, np.argmin(x)] = w[-1, np.argmax(x)] = 1.0
    return w / w.sum(axis=1, keepdims=True)


@dataclass
class LipModel:
    """The rig's four lip curves and how its shape keys move them.

    ``mapping`` turns FAPs into the rig's shape-key weights (the default rig's table
    unless given). Each curve is SAMPLES points, left to right in the rig's X; a
    sample is a fixed average of curve vertices, so it moves linearly with the keys:
    ``neutral`` (4 * SAMPLES, 3) and ``offsets`` (keys, 4 * SAMPLES, 3), keys in
    ``mapping.names`` order.
    """

    rig: Rig
    mapping: Mapping
    lines: dict[str, np.ndarray]  # vertex indices per curve
    neutral: np.ndarray
    offsets: np.ndarray

    @classmethod
    def from_rig(cls, rig: Rig, mapping: Mapping | None = None) -> LipModel:
        mapping = mapping or default_rig_mapping(rig.references)
        lines = _material_lines(rig) or _feature_lines(rig)
        # The outer curves end at the corner feature points, which may lie a little beyond
        # the lip colour, in the commissure: that is where the tracker puts its corners.
        ends = [rig.feature_points.get(fp) for fp in ("8.4", "8.3")]
        if None not in ends:
            for curve in ("outer_upper", "outer_lower"):
                v = lines[curve]
                lines[curve] = np.unique(np.concatenate([v, ends]))
                lines[curve] = lines[curve][np.argsort(rig.points[lines[curve], 0], kind="stable")]
        index = {n: i for i, n in enumerate(rig.shape_names)}
        dense = np.zeros((len(mapping.names), len(rig.points), 3))
        for k, name in enumerate(mapping.names):
            if name in index:  # a channel the rig lacks moves nothing
                s = index[name]
                dense[k, rig.shape_indices[s]] = rig.shape_offsets[s]
        neutral, offsets = [], []
        for curve in CURVES:
            v = lines[curve]
            sampler = _sampler(rig.points[v, 0].astype(np.float64), SAMPLES)
            neutral.append(sampler @ rig.points[v].astype(np.float64))
            offsets.append(np.einsum("sv,kvc->ksc", sampler, dense[:, v]))
        return cls(rig, mapping, lines, np.concatenate(neutral), np.concatenate(offsets, axis=1))

    def posed(self, weights: np.ndarray) -> np.ndarray:
        """Curve samples (B, 4 * SAMPLES, 3) for weights (B, keys) in ``mapping.names`` order."""
        flat = np.asarray(weights, float) @ self.offsets.reshape(len(self.offsets), -1)
        return self.neutral + flat.reshape(len(flat), -1, 3)

    def feature(self, name: str) -> np.ndarray:
        return self.rig.feature(name).astype(np.float64)


class RayCaster(Protocol):
    """What the loop needs from a 3-D engine: the part of the posed model hit by rays.

    ``cast(weights, origins, directions)`` poses the model with shape-key ``weights``
    and returns, per ray, the hit point (NaN when the ray misses) and the name of the
    material hit (None when it misses). Rays are in the rig's object space.
    """

    def cast(
        self, weights: dict[str, float], origins: np.ndarray, directions: np.ndarray
    ) -> tuple[np.ndarray, list[str | None]]: ...


class MeshCaster:
    """:class:`RayCaster` on the rig's own mesh, near the mouth only, in numpy.

    Each ray is tested (Moller-Trumbore) against the few triangles whose bounding sphere
    it meets, among the faces within ``radius`` of the mouth (a tenth of the default
    head), whose vertices alone are posed. No bounding-volume tree: the mesh is posed anew
    for every cast, and building one would take 80 ms. (trimesh has the same test, but
    importing it pulls in scipy, 1.2 s, longer than a whole bake of a short clip.)
    """

    def __init__(self, rig: Rig, radius: float = 0.06):
        triangles = rig.triangles()
        owner = np.repeat(np.arange(len(rig.face_counts)), np.maximum(rig.face_counts - 2, 0))
        centre = rig.feature("2.2") if "2.2" in rig.feature_points else rig.points.mean(axis=0)
        near = (np.linalg.norm(rig.points - centre, axis=1) < radius)[triangles].all(axis=1)
        self.triangles = triangles[near]
        # Bounding-sphere radius of each triangle, with room for the keys' stretching.
        corners = rig.points[self.triangles].astype(np.float64)
        spread = np.linalg.norm(corners - corners.mean(axis=1, keepdims=True), axis=2).max(axis=1)
        self.radius = 1.5 * spread + 1e-4
        self._radius2 = self.radius**2
        material = np.full(len(rig.face_counts), -1)
        for i, m in enumerate(rig.materials):
            material[m.faces] = i
        self.names = [m.name for m in rig.materials]
        self.triangle_material = material[owner[near]]
        # Only the vertices of these triangles are posed (a third of the head's).
        used, local = np.unique(self.triangles, return_inverse=True)
        self._part = rig.vertices_only(used)
        self._local = local.reshape(self.triangles.shape)  # the triangles in the part's vertices

    def cast(self, weights, origins, directions):
        posed = self._part.pose({k: v for k, v in weights.items() if k in self._part.shape_names})
        origins = np.asarray(origins, float)
        directions = np.asarray(directions, float)
        hits = np.full(origins.shape, np.nan)
        parts: list[str | None] = [None] * len(origins)
        t = self._local
        centre = (posed[t[:, 0]] + posed[t[:, 1]] + posed[t[:, 2]]) / 3.0
        for r, (o, d) in enumerate(zip(origins, directions, strict=True)):
            # The triangles whose bounding sphere the ray meets (by the squared distance from
            # its line: the spheres' margin makes rounding immaterial).
            rel = centre - o
            along = rel @ (d / np.linalg.norm(d))
            cand = np.flatnonzero(np.einsum("ij,ij->i", rel, rel) - along * along <= self._radius2)
            depth = _ray_triangles(o, d, posed[t[cand]])
            if cand.size == 0 or not np.isfinite(depth).any():
                continue
            first = int(np.nanargmin(depth))
            hits[r] = o + depth[first] * d
            m = self.triangle_material[cand[first]]
            parts[r] = self.names[m] if m >= 0 else "mesh"
        return hits, parts


def _ray_triangles(origin: np.ndarray, direction: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Distance along the ray to each triangle (T, 3, 3) it hits in front, NaN elsewhere
    (Moller and Trumbore 1997)."""
    e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - tris[:, 0]
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ direction) * inv
    depth = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= -1e-9) & (v >= -1e-9) & (u + v <= 1 + 1e-9) & (depth > 0)
    return np.where(hit, depth, np.nan)

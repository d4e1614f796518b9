"""Animated rig files: USD (UsdSkel blend shapes), glTF 2.0 (morph targets), CSV.

An :class:`Animation` is shape-key weights over frames (frame 0 = the footage's first
frame, at the footage's rate). Every writer is bpy-free and atomic.

* USD: the rig (rig.build_stage: SkelRoot, Skeleton, Mesh with sparse BlendShapes) plus
  a SkelAnimation whose ``blendShapeWeights`` are time-sampled at each frame (time code =
  frame number, ``timeCodesPerSecond`` = the frame rate), bound as the skeleton's
  ``skel:animationSource``.
* glTF: one mesh (a primitive per material, sharing the vertices), a sparse morph target
  per shape key, ``extras.targetNames``, and a ``weights`` animation in seconds (LINEAR).
  Y up as glTF wants (the rig is Z up): (x, y, z) = (X, Z, -Y), the face toward +Z.
  ``.glb`` is binary; ``.gltf`` embeds its buffer as a data URI (one file, atomic).
"""

from __future__ import annotations

import base64
import contextlib
import csv
import json
import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..atomic import OutputError, atomic_path
from ..model.rig import Rig, RigError, build_stage, pxr_reason

USD_SUFFIXES = {".usd", ".usda", ".usdc"}
GLTF_SUFFIXES = {".glb", ".gltf"}
#: The rig's axes (Z up, -Y forward) to glTF's (Y up, +Z forward).
TO_GLTF = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


@dataclass
class Animation:
    """Shape-key weights per frame: ``weights`` (F, len(names)), frame i at time i / fps."""

    names: list[str]
    weights: np.ndarray
    fps: float

    @property
    def frame_count(self) -> int:
        return len(self.weights)

    @classmethod
    def from_document(cls, document: dict) -> Animation:
        """The weights of a track document with FAPs (faps.add_faps), every frame."""
        frames = document["frames"]
        if not frames or "weights" not in frames[0]:
            raise OutputError(f"{document.get('source', 'track')}: the track has no shape-key weights")
        names = list(frames[0]["weights"])
        weights = np.array([[f["weights"][n] for n in names] for f in frames], np.float32)
        return cls(names, weights, float(document.get("fps") or 25.0))


def check_shapes(rig: Rig, animation: Animation, source: str = "rig") -> None:
    """The rig must have every shape key the animation drives."""
    missing = [n for n in animation.names if n not in rig.shape_names]
    if missing:
        shown = ", ".join(missing[:6]) + (" ..." if len(missing) > 6 else "")
        raise RigError(
            f"{source}: the rig has no shape keys named {shown} ({len(missing)} of the "
            f"{len(animation.names)} the mapping drives); pass --mapping with a table for its own keys"
        )


# -- USD ------------------------------------------------------------------------------------


@contextlib.contextmanager
def _usd_errors(path: Path):
    """pxr's errors while writing (a full disk, a folder gone: Tf.ErrorException, several
    lines of C++ context) as one OutputError naming the file; the temporary goes with it."""
    try:
        yield
    except Exception as exc:
        if type(exc).__module__.startswith("pxr"):
            raise OutputError(f"{path}: cannot be written ({pxr_reason(exc)})") from None
        raise


def write_usd(path: str | os.PathLike, rig: Rig, animation: Animation) -> None:
    """The rig and its animation as USD, atomically: one file for .usd and .usdc; for
    .usda the animation in text over the rig in a binary sublayer NAME.rig.usdc beside
    it (the usual USD layering: a text file of the whole 16k-vertex mesh would be 2.5 MB
    that nobody reads, and slower to write than everything else together)."""
    from pxr import Usd, UsdGeom

    check_shapes(rig, animation)
    path = Path(path)
    if path.suffix.lower() == ".usda":
        rig_path = sublayer(path)
        with atomic_path(rig_path) as tmp, _usd_errors(rig_path):
            stage = Usd.Stage.CreateNew(tmp)
            build_stage(rig, stage)
            stage.GetRootLayer().Save()
    with atomic_path(path) as tmp, _usd_errors(path):
        # The temporary name keeps the suffix, which picks the file format; it sits beside
        # the final one, so the sublayer's relative path resolves.
        stage = Usd.Stage.CreateNew(tmp)
        if path.suffix.lower() == ".usda":
            stage.GetRootLayer().subLayerPaths.append("./" + rig_path.name)
            root_path = "/" + stage.GetPseudoRoot().GetChildren()[0].GetName()
            skeleton = stage.GetPrimAtPath(root_path + "/Skeleton")
            UsdGeom.SetStageMetersPerUnit(stage, 1.0)
            stage.SetDefaultPrim(stage.GetPrimAtPath(root_path))
        else:
            root, skeleton, _ = build_stage(rig, stage)
            root_path, skeleton = str(root.GetPath()), skeleton.GetPrim()
        _author_animation(stage, root_path, skeleton, animation)
        stage.GetRootLayer().Save()


def write_animation(path: str | os.PathLike, rig: Rig, animation: Animation) -> list[Path]:
    """``rig`` animated by ``animation`` as USD or glTF, as the suffix of ``path`` says
    (USD_SUFFIXES, GLTF_SUFFIXES). Returns the files written: a .usda's rig goes in a
    binary sublayer beside it."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in USD_SUFFIXES:
        write_usd(path, rig, animation)
        return [sublayer(path), path] if suffix == ".usda" else [path]
    if suffix in GLTF_SUFFIXES:
        write_gltf(path, rig, animation)
        return [path]
    raise OutputError(f"{path}: not a USD or glTF file name")


def sublayer(path: str | os.PathLike) -> Path:
    """The binary sublayer that holds the rig of a .usda export: NAME.rig.usdc beside it."""
    path = Path(path)
    return path.with_name(path.stem + ".rig.usdc")


def _author_animation(stage, root_path: str, skeleton, animation: Animation) -> None:
    """A SkelAnimation of the weights at every frame, bound to the skeleton, and the
    stage's time and axis metadata."""
    from pxr import Sdf, UsdGeom, UsdSkel, Vt

    anim = UsdSkel.Animation.Define(stage, root_path + "/Speech")
    anim.CreateJointsAttr(Vt.TokenArray(["root"]))
    anim.CreateBlendShapesAttr(Vt.TokenArray(animation.names))
    weights = anim.CreateBlendShapeWeightsAttr()
    # Samples straight into the layer, notifications batched: three times faster than
    # setting the attribute frame by frame.
    layer, attr = stage.GetRootLayer(), weights.GetPath()
    rows = np.ascontiguousarray(animation.weights, np.float32)
    with Sdf.ChangeBlock():
        for frame, row in enumerate(rows):
            layer.SetTimeSample(attr, float(frame), Vt.FloatArray.FromNumpy(row))
    UsdSkel.BindingAPI(skeleton).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    stage.SetTimeCodesPerSecond(animation.fps)
    stage.SetFramesPerSecond(animation.fps)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(max(0, animation.frame_count - 1))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    layer.documentation = "Lip animation baked by liptrack"
    layer.customLayerData = {"liptrack": {"frames": animation.frame_count}}


# -- glTF -----------------------------------------------------------------------------------


class _Buffer:
    """The binary buffer of a glTF file, with its buffer views and accessors."""

    def __init__(self):
        self.chunks: list[bytes] = []
        self.length = 0
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def view(self, data: np.ndarray, target: int | None = None) -> int:
        raw = np.ascontiguousarray(data).tobytes()
        pad = (-self.length) % 4
        if pad:
            self.chunks.append(b"\0" * pad)
            self.length += pad
        view = {"buffer": 0, "byteOffset": self.length, "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        self.chunks.append(raw)
        self.length += len(raw)
        self.views.append(view)
        return len(self.views) - 1

    def accessor(self, data: np.ndarray, kind: str, target: int | None = None, bounds: bool = False) -> int:
        component = {np.float32: 5126, np.uint32: 5125, np.uint16: 5123}[data.dtype.type]
        acc = {
            "bufferView": self.view(data, target),
            "componentType": component,
            "count": int(len(data)),
            "type": kind,
        }
        if bounds:
            acc["min"], acc["max"] = _bounds(data)
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def sparse(self, count: int, indices: np.ndarray, values: np.ndarray) -> int:
        """A VEC3 float accessor of ``count`` elements, zero but at ``indices``."""
        order = np.argsort(indices)
        indices, values = indices[order].astype(np.uint32), values[order].astype(np.float32)
        full_min, full_max = _bounds(values)
        if len(values) < count:  # the zeros count too
            full_min = [min(v, 0.0) for v in full_min]
            full_max = [max(v, 0.0) for v in full_max]
        acc = {
            "componentType": 5126,
            "count": int(count),
            "type": "VEC3",
            "min": full_min,
            "max": full_max,
            "sparse": {
                "count": int(len(indices)),
                "indices": {"bufferView": self.view(indices), "componentType": 5125},
                "values": {"bufferView": self.view(values)},
            },
        }
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def data(self) -> bytes:
        pad = (-self.length) % 4
        return b"".join(self.chunks) + b"\0" * pad


def _bounds(data: np.ndarray) -> tuple[list, list]:
    values = data.reshape(len(data), -1)
    if values.dtype.kind == "f":
        return values.min(axis=0).astype(float).tolist(), values.max(axis=0).astype(float).tolist()
    return values.min(axis=0).astype(int).tolist(), values.max(axis=0).astype(int).tolist()


def _srgb(linear) -> list[float]:
    return [float(v) for v in np.clip(linear, 0, 1)] + [1.0]


def gltf_document(rig: Rig, animation: Animation) -> tuple[dict, bytes]:
    """The glTF JSON and its binary buffer for ``rig`` animated by ``animation``."""
    check_shapes(rig, animation)
    buf = _Buffer()
    points = (rig.points.astype(np.float64) @ TO_GLTF.T).astype(np.float32)
    position = buf.accessor(points, "VEC3", target=34962, bounds=True)
    attributes = {"POSITION": position}
    if rig.colours is not None:
        attributes["COLOR_0"] = buf.accessor(rig.colours.astype(np.float32), "VEC3", target=34962)
    targets = []
    for idx, off in zip(rig.shape_indices, rig.shape_offsets, strict=True):
        delta = (np.asarray(off, np.float64) @ TO_GLTF.T).astype(np.float32)
        targets.append({"POSITION": buf.sparse(len(points), np.asarray(idx), delta)})
    triangles = rig.triangles()
    # Which face each triangle comes from, to split the triangles by material.
    owner = np.repeat(np.arange(len(rig.face_counts)), np.maximum(rig.face_counts - 2, 0))
    groups = [(m.name, m.colour, m.roughness, np.isin(owner, m.faces)) for m in rig.materials]
    covered = np.zeros(len(triangles), bool)
    for *_, mask in groups:
        covered |= mask
    if not rig.materials or not covered.all():
        groups.append(("default", (0.8, 0.8, 0.8), 0.6, ~covered))
    materials, primitives = [], []
    for name, colour, roughness, mask in groups:
        if not mask.any():
            continue
        indices = buf.accessor(triangles[mask].astype(np.uint32).ravel(), "SCALAR", target=34963)
        materials.append(
            {
                "name": name,
                "pbrMetallicRoughness": {
                    "baseColorFactor": _srgb(colour),
                    "metallicFactor": 0.0,
                    "roughnessFactor": float(roughness),
                },
            }
        )
        primitives.append(
            {"attributes": attributes, "indices": indices, "material": len(materials) - 1, "targets": targets}
        )
    # Every shape key is a target; the animation drives those it names, the rest stay 0.
    column = {n: i for i, n in enumerate(animation.names)}
    weights = np.zeros((animation.frame_count, len(rig.shape_names)), np.float32)
    for k, name in enumerate(rig.shape_names):
        if name in column:
            weights[:, k] = animation.weights[:, column[name]]
    times = (np.arange(animation.frame_count) / animation.fps).astype(np.float32)
    doc = {
        "asset": {"version": "2.0", "generator": "liptrack"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": rig.name, "mesh": 0}],
        "meshes": [
            {
                "name": rig.name,
                "primitives": primitives,
                "weights": [0.0] * len(rig.shape_names),
                "extras": {"targetNames": list(rig.shape_names)},
            }
        ],
        "materials": materials,
    }
    if animation.frame_count:
        time_acc = buf.accessor(times, "SCALAR", bounds=True)
        weight_acc = buf.accessor(weights.ravel(), "SCALAR")
        doc["animations"] = [
            {
                "name": "speech",
                "samplers": [{"input": time_acc, "output": weight_acc, "interpolation": "LINEAR"}],
                "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
            }
        ]
    data = buf.data()
    doc["buffers"] = [{"byteLength": len(data)}]
    doc["bufferViews"] = buf.views
    doc["accessors"] = buf.accessors
    return doc, data


def write_gltf(path: str | os.PathLike, rig: Rig, animation: Animation) -> None:
    """The animated rig as ``.glb`` (binary) or ``.gltf`` (buffer embedded), atomically."""
    path = Path(path)
    doc, data = gltf_document(rig, animation)
    if path.suffix.lower() == ".gltf":
        doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(data).decode()
        with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as f:
            json.dump(doc, f, separators=(",", ":"))
        return
    text = json.dumps(doc, separators=(",", ":")).encode()
    text += b" " * ((-len(text)) % 4)
    total = 12 + 8 + len(text) + 8 + len(data)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(struct.pack("<4sII", b"glTF", 2, total))
        f.write(struct.pack("<I4s", len(text), b"JSON") + text)
        f.write(struct.pack("<I4s", len(data), b"BIN\0") + data)


def read_glb(path: str | os.PathLike) -> tuple[dict, bytes]:
    """The JSON and binary chunks of a ``.glb`` file (for checks and tests)."""
    raw = Path(path).read_bytes()
    magic, version, total = struct.unpack_from("<4sII", raw, 0)
    if magic != b"glTF" or version != 2 or total != len(raw):
        raise ValueError(f"{path}: not a glTF 2.0 binary")
    length, kind = struct.unpack_from("<I4s", raw, 12)
    doc = json.loads(raw[20 : 20 + length])
    offset = 20 + length
    data = b""
    if offset < len(raw):
        blen, _ = struct.unpack_from("<I4s", raw, offset)
        data = raw[offset + 8 : offset + 8 + blen]
    return doc, data


def gltf_weights(doc: dict, data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Times (F,) and weights (F, targets) of a glTF file's first weights animation."""
    sampler = doc["animations"][0]["samplers"][0]

    def read(index):
        acc = doc["accessors"][index]
        view = doc["bufferViews"][acc["bufferView"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        return np.frombuffer(data, np.float32, acc["count"], start)

    times, weights = read(sampler["input"]), read(sampler["output"])
    return times, weights.reshape(len(times), -1)


# -- CSV ------------------------------------------------------------------------------------


def write_csv(path: str | os.PathLike, document: dict) -> None:
    """Control points and FAPs of every frame, one row each, for spreadsheets."""
    from ..model.faps import FAP_NUMBERS
    from ..names import POINT_NAMES

    header = ["frame", "time", "status"]
    header += [f"{n}_{axis}" for n in POINT_NAMES for axis in "xy"]
    header += [f"fap{n}" for n in FAP_NUMBERS]
    with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        out = csv.writer(f)
        out.writerow(header)
        for frame in document["frames"]:
            row = [frame["frame"], frame["time"], frame["status"]]
            points = frame.get("points") or {}
            row += [points[n][i] if n in points else "" for n in POINT_NAMES for i in (0, 1)]
            faps = frame.get("faps") or {}
            row += [faps.get(str(n), "") for n in FAP_NUMBERS]
            out.writerow(row)

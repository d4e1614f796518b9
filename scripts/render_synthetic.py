"""Render the default rig speaking a known FAP sequence, with exact ground truth (Cycles, CPU).

    python scripts/render_synthetic.py [--condition clean|lamp_switch|...|all] [--frames N]
                                       [--samples S] [--out out/synthetic]

Writes, per condition, ``<condition>.mp4`` (360x288, 25 fps) and ``<condition>.truth.json``
(the six control points per frame in the liptrack.track/1 layout, with the FAPs and the
weights that posed the rig, and which points the lips hide). The scene: the rig with its
shape keys, skin/lip/teeth/cavity/eye materials, a key light, a fill light, a studio
backdrop; the conditions switch a lamp on mid-clip, move the key light to the side, make
the lips glossy, sway the head, add noise and compression, or change skin and lip tones.

Also a function the tests call: :func:`render_clip`.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from liptrack.atomic import atomic_path
from liptrack.bench.synthetic import (
    CONDITIONS,
    FPS,
    TONES,
    Condition,
    SyntheticClip,
    degrade,
    head_transform,
)
from liptrack.model.rig import Rig, load_rig

ROOT = Path(__file__).resolve().parents[1]

BACKDROP = (0.08, 0.22, 0.35)  # a blue studio backdrop, as in the GRID corpus
LAMP_POWER = 6.0  # watts of the lamp switched on halfway through (lamp_switch)


def _material(bpy, name, colour, roughness, specular=0.5, coat=0.0):
    m = bpy.data.materials.new(name)
    if m.node_tree is None:  # Blender 5 gives new materials a node tree; 4.x needs use_nodes
        m.use_nodes = True
    bsdf = m.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*colour, 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    if "Specular IOR Level" in bsdf.inputs:
        bsdf.inputs["Specular IOR Level"].default_value = specular
    if coat and "Coat Weight" in bsdf.inputs:
        bsdf.inputs["Coat Weight"].default_value = coat
        bsdf.inputs["Coat Roughness"].default_value = 0.05
    return m


def build_scene(rig: Rig, clip: SyntheticClip, samples: int):
    """A fresh Blender scene with the rig, its shape keys, materials, lights and camera."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    mesh = bpy.data.meshes.new("Head")
    counts, flat = rig.face_counts, rig.face_indices
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    faces = [flat[s : s + n].tolist() for s, n in zip(starts, counts, strict=True)]
    mesh.from_pydata(rig.points.astype(float).tolist(), [], faces)
    mesh.update()
    obj = bpy.data.objects.new("Head", mesh)
    scene.collection.objects.link(obj)
    mesh.polygons.foreach_set("use_smooth", [True] * len(mesh.polygons))

    skin, lips = TONES[clip.condition.tone]
    tones = {
        "skin": (skin, 0.5, 0.4, 0.0),
        "lips": (
            lips,
            0.12 if clip.condition.specular_lips else 0.45,
            0.9 if clip.condition.specular_lips else 0.4,
            0.8 if clip.condition.specular_lips else 0.0,
        ),
        "teeth": ((0.85, 0.82, 0.74), 0.3, 0.5, 0.0),
        "cavity": ((0.04, 0.01, 0.012), 0.9, 0.1, 0.0),
        "eye_white": ((0.9, 0.9, 0.88), 0.15, 0.5, 0.0),
        "iris": ((0.12, 0.16, 0.25), 0.15, 0.5, 0.0),
    }
    index = np.zeros(len(faces), np.int32)
    for k, m in enumerate(rig.materials):
        colour, rough, spec, coat = tones[m.name]
        mesh.materials.append(_material(bpy, m.name, colour, rough, spec, coat))
        index[m.faces] = k
    mesh.polygons.foreach_set("material_index", index.tolist())

    obj.shape_key_add(name="Basis", from_mix=False)
    base = rig.points.astype(np.float64)
    for name, idx, off in zip(rig.shape_names, rig.shape_indices, rig.shape_offsets, strict=True):
        kb = obj.shape_key_add(name=name, from_mix=False)
        co = base.copy()
        co[idx] += off
        kb.data.foreach_set("co", co.ravel().tolist())
        kb.slider_min, kb.slider_max = 0.0, 1.0

    world = bpy.data.worlds.new("World")
    if world.node_tree is None:
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (*BACKDROP, 1.0)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.35
    scene.world = world

    def light(name, kind, energy, location, size=0.3):
        data = bpy.data.lights.new(name, kind)
        data.energy = energy
        if kind == "AREA":
            data.size = size
        lamp = bpy.data.objects.new(name, data)
        lamp.location = location
        direction = -np.asarray(location, float)
        lamp.rotation_mode = "QUATERNION"
        from mathutils import Vector

        lamp.rotation_quaternion = Vector(direction.tolist()).to_track_quat("-Z", "Y")
        scene.collection.objects.link(lamp)
        return data

    if clip.condition.side_light:
        key = light("Key", "AREA", 9.0, (0.9, -0.35, 0.15))
        fill = light("Fill", "AREA", 0.6, (-0.6, -0.8, 0.2))
    else:
        key = light("Key", "AREA", 5.0, (0.35, -0.9, 0.45))
        fill = light("Fill", "AREA", 2.0, (-0.6, -0.8, 0.1))
    lamp = light("Lamp", "POINT", 0.0, (-0.4, -0.6, 0.5)) if clip.condition.lamp_switch else None

    cam = clip.camera
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.sensor_width = 36.0
    cam_data.lens = cam.focal * 36.0 / cam.width
    cam_obj = bpy.data.objects.new("Camera", cam_data)
    from mathutils import Matrix

    right, down, forward = cam.rotation
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, -down, -forward, cam.position
    cam_obj.matrix_world = Matrix(m.tolist())
    scene.collection.objects.link(cam_obj)
    scene.camera = cam_obj

    r = scene.render
    r.engine = "CYCLES"
    r.resolution_x, r.resolution_y, r.resolution_percentage = cam.width, cam.height, 100
    r.fps = int(FPS)
    r.image_settings.file_format = "PNG"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = True
    scene.cycles.max_bounces = 3
    scene.view_settings.view_transform = "Standard"
    return obj, key, fill, lamp


def render_clip(
    condition: Condition | str,
    out_dir: str | Path,
    frames: int | None = None,
    samples: int = 12,
    progress: bool = True,
) -> tuple[Path, Path]:
    """Render one condition to ``out_dir``: (video path, truth path)."""
    import bpy
    import cv2
    from mathutils import Matrix

    if isinstance(condition, str):
        condition = CONDITIONS[condition]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rig = load_rig()
    clip = SyntheticClip.build(rig, condition, frames)
    obj, key, fill, lamp = build_scene(rig, clip, samples)
    blocks = obj.data.shape_keys.key_blocks
    n = len(clip.faps)
    video = out_dir / f"{condition.name}.mp4"
    truth = out_dir / f"{condition.name}.truth.json"
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp, atomic_path(video) as tmp_video:
        writer = cv2.VideoWriter(
            tmp_video, cv2.VideoWriter_fourcc(*"mp4v"), FPS, (clip.camera.width, clip.camera.height)
        )
        for i in range(n):
            for name in rig.shape_names:
                blocks[name].value = float(clip.weights[i].get(name, 0.0))
            obj.matrix_world = Matrix(head_transform(i, condition).tolist())
            if lamp is not None:
                lamp.energy = LAMP_POWER if i >= n // 2 else 0.0
            bpy.context.scene.render.filepath = str(Path(tmp) / "frame.png")
            bpy.ops.render.render(write_still=True)
            image = cv2.imread(str(Path(tmp) / "frame.png"))
            writer.write(degrade(image, condition, i))
            if progress:
                rate = (time.perf_counter() - started) / (i + 1)
                print(f"\r{condition.name}: frame {i + 1}/{n} ({rate:.2f} s/frame)", end="", file=sys.stderr)
        writer.release()
    if progress:
        print(file=sys.stderr)
    document = clip.truth(video.name)
    with atomic_path(truth) as tmp, open(tmp, "w") as f:
        json.dump(document, f)
    return video, truth


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--condition", default="all", help="a condition name, or 'all': " + ", ".join(CONDITIONS))
    ap.add_argument("--frames", type=int, default=None, help="render only the first N frames")
    ap.add_argument("--samples", type=int, default=12, help="Cycles samples per pixel (denoised)")
    ap.add_argument("--out", default=str(ROOT / "out" / "synthetic"))
    args = ap.parse_args()
    names = list(CONDITIONS) if args.condition == "all" else [args.condition]
    for name in names:
        if name not in CONDITIONS:
            print(
                f"render_synthetic: unknown condition {name!r} (known: {', '.join(CONDITIONS)})",
                file=sys.stderr,
            )
            return 2
        t0 = time.perf_counter()
        video, truth = render_clip(name, args.out, args.frames, args.samples)
        print(f"{video} and {truth}: {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

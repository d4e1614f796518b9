"""Blender data in and out of the core: rig, ray caster, frame mapping, f-curves, tracks.

Nothing here tracks, converts or corrects: the ``liptrack`` package does, on arrays.
"""

import json
from pathlib import Path

import bpy
import numpy as np

from liptrack.errors import LiptrackError
from liptrack.loop.feedback import FeedbackParams
from liptrack.model.dynamics import DynamicsParams
from liptrack.model.faps import AnimationParams
from liptrack.model.retarget import load_mapping, parse_gains
from liptrack.model.rig import Material, Rig

HERE = Path(__file__).resolve().parent
# The built extension carries the rig's files; run from the source tree, they are the repo's.
RIGS = HERE / "rigs" if (HERE / "rigs").is_dir() else HERE.parents[1] / "rigs"
DEFAULT_RIG = RIGS / "default_head.usdc"
MAPPING_FILES = {"DEFAULT": RIGS / "default_head.map.json", "ARKIT": RIGS / "arkit.map.json"}
#: Custom properties the add-rig operator puts on the default head (USD import drops them).
FEATURES_PROP, REFERENCES_PROP = "liptrack_feature_points", "liptrack_references"


class AddonError(LiptrackError):
    """Something the user must fix; the operators report it as one line."""


# -- settings -> core parameters -------------------------------------------------------------


def mapping(settings):
    if settings.mapping == "CUSTOM":
        path = bpy.path.abspath(settings.mapping_file)
        if not settings.mapping_file:
            raise AddonError("choose a mapping table file, or another mapping")
        table = load_mapping(path)
    else:
        table = load_mapping(MAPPING_FILES[settings.mapping])
    gains = parse_gains(settings.gains)
    return table.with_gain(gains) if gains else table


def animation_params(settings) -> AnimationParams:
    frame_range = None
    if settings.calibration_start >= 0 and settings.calibration_end >= settings.calibration_start:
        frame_range = (settings.calibration_start, settings.calibration_end)
    return AnimationParams(
        frame_range=frame_range,
        mirrored=settings.mirrored,
        dynamics=DynamicsParams(time_constant=settings.time_constant, damping=settings.damping),
        mapping=mapping(settings),
    )


def feedback_params(settings) -> FeedbackParams:
    return FeedbackParams(enabled=settings.feedback, threshold=settings.threshold)


# -- the rig ---------------------------------------------------------------------------------


def rig_from_object(obj) -> Rig:
    """The core's Rig of a mesh object with shape keys: its basis, faces, keys (sparse),
    materials, and the feature points and reference magnitudes in its custom properties.
    Object space: the loop's camera and rays live there."""
    mesh = obj.data
    keys = mesh.shape_keys
    if keys is None or len(keys.key_blocks) < 2:
        raise AddonError(f"{obj.name}: the mesh has no shape keys to animate")
    n = len(mesh.vertices)
    basis = np.empty(n * 3, np.float32)
    keys.reference_key.data.foreach_get("co", basis)
    basis = basis.reshape(n, 3)
    counts = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_total", counts)
    indices = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", indices)
    names, shape_indices, shape_offsets = [], [], []
    co = np.empty(n * 3, np.float32)
    for block in keys.key_blocks:
        if block == keys.reference_key:
            continue
        block.data.foreach_get("co", co)
        delta = co.reshape(n, 3) - basis
        moved = np.flatnonzero(np.abs(delta).max(axis=1) > 1e-9).astype(np.int32)
        names.append(block.name)
        shape_indices.append(moved)
        shape_offsets.append(delta[moved])
    material_index = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("material_index", material_index)
    materials = []
    for i, slot in enumerate(obj.material_slots):
        if slot.material is None:
            continue
        colour = tuple(slot.material.diffuse_color[:3])
        materials.append(
            Material(slot.material.name.split(".")[0], colour, np.flatnonzero(material_index == i))
        )
    colours = None
    attr = mesh.attributes.get("displayColor")
    if attr is not None and attr.domain == "POINT" and attr.data_type in ("FLOAT_COLOR", "FLOAT_VECTOR"):
        values = np.empty(n * (4 if attr.data_type == "FLOAT_COLOR" else 3), np.float32)
        attr.data.foreach_get("color" if attr.data_type == "FLOAT_COLOR" else "vector", values)
        colours = values.reshape(n, -1)[:, :3]
    features = json.loads(obj.get(FEATURES_PROP, "{}"))
    references = json.loads(obj.get(REFERENCES_PROP, "{}"))
    return Rig(
        basis,
        counts,
        indices,
        names,
        shape_indices,
        shape_offsets,
        features,
        references,
        colours,
        materials,
        obj.name,
    )


class BVHCaster:
    """The core's RayCaster on the evaluated mesh: the shape keys set to the weights, a
    BVH tree of the result, rays in object space; the key values are put back after.
    The tree of the last weights is kept: a frame's bad points share one pose."""

    def __init__(self, obj):
        self.obj = obj
        self._pose = None  # (weights, tree, polygon of each triangle, material of each polygon)

    def _tree(self, weights):
        from mathutils.bvhtree import BVHTree

        key = tuple(sorted((k, round(float(v), 6)) for k, v in weights.items()))
        if self._pose is not None and self._pose[0] == key:
            return self._pose[1:]
        blocks = self.obj.data.shape_keys.key_blocks
        saved = {b.name: b.value for b in blocks}
        try:
            for b in blocks:
                if b != self.obj.data.shape_keys.reference_key:
                    b.value = float(weights.get(b.name, 0.0))
            depsgraph = bpy.context.evaluated_depsgraph_get()
            depsgraph.update()
            evaluated = self.obj.evaluated_get(depsgraph)
            tree = BVHTree.FromObject(evaluated, depsgraph)
            mesh = evaluated.to_mesh()
            try:
                mesh.calc_loop_triangles()
                triangle_polygon = np.empty(len(mesh.loop_triangles), np.int32)
                mesh.loop_triangles.foreach_get("polygon_index", triangle_polygon)
                polygon_material = np.empty(len(mesh.polygons), np.int32)
                mesh.polygons.foreach_get("material_index", polygon_material)
            finally:
                evaluated.to_mesh_clear()
        finally:
            for b in blocks:
                b.value = saved[b.name]
        self._pose = (key, tree, triangle_polygon, polygon_material)
        return self._pose[1:]

    def cast(self, weights, origins, directions):
        from mathutils import Vector

        tree, triangle_polygon, polygon_material = self._tree(weights)
        slots = self.obj.material_slots
        hits = np.full((len(origins), 3), np.nan)
        parts = [None] * len(origins)
        for r, (o, d) in enumerate(zip(origins, directions, strict=True)):
            location, _, index, _ = tree.ray_cast(Vector(o), Vector(d))
            if location is None:
                continue
            hits[r] = tuple(location)
            polygon = triangle_polygon[index] if len(triangle_polygon) else index
            slot = slots[polygon_material[polygon]] if slots else None
            parts[r] = slot.material.name.split(".")[0] if slot and slot.material else "mesh"
        return hits, parts


# -- clip frames and scene frames --------------------------------------------------------------


def scene_frame(clip, scene, index: int) -> float:
    """The scene frame of footage frame ``index`` (0 = the movie's first): the clip starts at
    ``frame_start``, ``frame_offset`` skips its first frames, and a clip filmed at another
    rate than the scene's is stretched to keep time."""
    scene_fps = scene.render.fps / scene.render.fps_base
    clip_fps = clip.fps if clip.fps > 0 else scene_fps
    return clip.frame_start + (index - clip.frame_offset) * scene_fps / clip_fps


def clip_frame(clip, index: int) -> int:
    """The Clip Editor's frame of footage frame ``index``: the editor shows the clip frame by
    frame from ``frame_start`` (after ``frame_offset`` skipped frames), whatever its rate."""
    return clip.frame_start + index - clip.frame_offset


def footage_path(clip) -> Path:
    if clip is None:
        raise AddonError("choose a Movie Clip")
    path = Path(bpy.path.abspath(clip.filepath))
    if not path.exists():
        raise AddonError(f"{path}: the clip's file is missing")
    return path


# -- the track document, kept in the .blend ----------------------------------------------------


def _text_name(clip) -> str:
    return f"liptrack {clip.name}.json"


def store_document(clip, document: dict) -> None:
    """The track as a text block of the .blend, a frame per line (Blender's text editor
    takes seconds over one line of hundreds of kilobytes, milliseconds over short ones)."""
    text = bpy.data.texts.get(_text_name(clip)) or bpy.data.texts.new(_text_name(clip))
    head = {k: v for k, v in document.items() if k != "frames"}
    frames = ",\n".join(json.dumps(f, separators=(",", ":")) for f in document["frames"])
    body = json.dumps(head, separators=(",", ":"))[:-1] + (',"frames":[\n' if head else '{"frames":[\n')
    text.from_string(body + frames + "\n]}")


def load_document(clip) -> dict:
    text = bpy.data.texts.get(_text_name(clip)) if clip is not None else None
    if text is None:
        raise AddonError("track the clip first")
    return json.loads(text.as_string())


def clear_document(clip) -> None:
    text = bpy.data.texts.get(_text_name(clip))
    if text is not None:
        bpy.data.texts.remove(text)


# -- baking ------------------------------------------------------------------------------------


def bake_weights(obj, document: dict, clip, scene) -> int:
    """Shape-key f-curves from the track's weights, one key per footage frame at its scene
    frame, written in bulk (Blender 5.0 slotted actions). Returns the keys per curve."""
    from bpy_extras import anim_utils

    frames = document["frames"]
    if not frames or "weights" not in frames[0]:
        raise AddonError("the track has no weights: it could not be calibrated")
    key = obj.data.shape_keys
    names = [n for n in frames[0]["weights"] if n in key.key_blocks]
    missing = [n for n in frames[0]["weights"] if n not in key.key_blocks]
    if missing:
        raise AddonError(f"{obj.name} has no shape keys named {', '.join(missing[:5])}: choose its mapping")
    clear_animation(obj)
    action = bpy.data.actions.new(f"{obj.name} liptrack")
    key.animation_data_create()
    key.animation_data.action = action
    if key.animation_data.action_slot is None:
        key.animation_data.action_slot = action.slots.new(id_type="KEY", name=key.name)
    times = np.array([scene_frame(clip, scene, f["frame"]) for f in frames], np.float32)
    values = np.array([[f["weights"][n] for n in names] for f in frames], np.float32)
    bag = anim_utils.action_ensure_channelbag_for_slot(action, key.animation_data.action_slot)
    for k, name in enumerate(names):
        curve = bag.fcurves.new(f'key_blocks["{name}"].value')
        curve.keyframe_points.add(len(frames))
        curve.keyframe_points.foreach_set("co", np.stack([times, values[:, k]], axis=1).ravel())
        curve.keyframe_points.foreach_set("interpolation", [1] * len(frames))  # LINEAR
        curve.update()
    return len(frames)


def clear_animation(obj) -> None:
    key = obj.data.shape_keys
    if key is None:
        return
    if key.animation_data is not None:
        action = key.animation_data.action
        key.animation_data_clear()
        if action is not None and action.users == 0:
            bpy.data.actions.remove(action)
    for block in key.key_blocks:
        if block != key.reference_key:
            block.value = 0.0


# -- 2D tracks on the clip ---------------------------------------------------------------------


def write_tracks(clip, document: dict) -> int:
    """One 2D track per control point, a marker on every frame that has the point."""
    from liptrack.names import POINT_NAMES

    width, height = document["width"], document["height"]
    tracks = clip.tracking.tracks
    count = 0
    for name in POINT_NAMES:
        old = tracks.get(f"liptrack {name}")
        if old is not None:
            tracks.remove(old)
        first = next((f for f in document["frames"] if f.get("points")), None)
        if first is None:
            continue
        track = tracks.new(name=f"liptrack {name}", frame=clip_frame(clip, first["frame"]))
        for f in document["frames"]:
            if not f.get("points"):
                continue
            x, y = f["points"][name]
            # Normalised, origin at the bottom left (the track file's is the top left).
            track.markers.insert_frame(clip_frame(clip, f["frame"]), co=(x / width, 1 - y / height))
            count += 1
    return count


# -- the camera of the calibration -------------------------------------------------------------


def camera_object(rig_obj, camera, clip, scene, name: str = "Liptrack camera"):
    """A Blender camera where the feedback loop aligned its pinhole camera (in the rig's
    object space), the clip as its background, the scene at the clip's resolution."""
    from mathutils import Matrix

    data = bpy.data.cameras.get(name) or bpy.data.cameras.new(name)
    obj = bpy.data.objects.get(name) or bpy.data.objects.new(name, data)
    if obj.name not in scene.collection.objects:
        scene.collection.objects.link(obj)
    right, down, forward = (np.asarray(v, float) for v in camera["rotation"])
    basis = np.column_stack([right, -down, -forward])  # Blender's camera looks down its -Z, Y up
    local = Matrix(np.vstack([np.column_stack([basis, camera["position"]]), [0, 0, 0, 1]]).tolist())
    obj.matrix_world = rig_obj.matrix_world @ local
    data.sensor_fit = "HORIZONTAL"
    data.sensor_width = 36.0
    scene.render.resolution_x, scene.render.resolution_y = camera["width"], camera["height"]
    data.lens = camera["focal_px"] * 36.0 / camera["width"]
    data.show_background_images = True
    background = data.background_images[0] if data.background_images else data.background_images.new()
    background.source = "MOVIE_CLIP"
    background.clip = clip
    scene.camera = obj
    return obj


# -- live link -----------------------------------------------------------------------------------


def apply_faps(obj, faps: dict, table) -> None:
    """Shape-key values of ``obj`` from one frame's FAPs through the mapping ``table``."""
    from liptrack.model.faps import FAP_NUMBERS

    blocks = obj.data.shape_keys.key_blocks
    values = table.apply(np.array([[faps.get(n, 0) for n in FAP_NUMBERS]], float), FAP_NUMBERS)[0]
    for name, value in zip(table.names, values.tolist(), strict=True):
        block = blocks.get(name)
        if block is not None:
            block.value = value

"""Contours and control points over the footage in the Clip Editor (gpu module); points the
feedback loop corrected in magenta, points it holds as occluded (the lips hidden there) in
grey. Registered only with a screen: in background mode
there is nothing to draw on and GPU drawing raises."""

import bpy

_handle = None
_cache: dict = {}  # clip name -> (text length, frames by footage index)

COLOURS = {"outer": (0.0, 1.0, 0.0, 1.0), "inner": (1.0, 0.86, 0.0, 1.0)}
POINT, CORRECTED, OCCLUDED = (1.0, 0.0, 0.0, 1.0), (1.0, 0.0, 1.0, 1.0), (0.67, 0.67, 0.67, 1.0)


def _frames(clip):
    import json

    text = bpy.data.texts.get(f"liptrack {clip.name}.json")
    if text is None:
        return None
    body = text.as_string()
    cached = _cache.get(clip.name)
    if cached is None or cached[0] != len(body):
        document = json.loads(body)
        cached = (len(body), {f["frame"]: f for f in document["frames"]}, document["height"])
        _cache[clip.name] = cached
    return cached


def _draw():
    import gpu
    from gpu_extras.batch import batch_for_shader

    context = bpy.context
    space = context.space_data
    clip = getattr(space, "clip", None)
    if clip is None:
        return
    found = _frames(clip)
    if found is None:
        return
    _, frames, height = found
    scene = context.scene
    scene_fps = scene.render.fps / scene.render.fps_base
    index = round(
        (scene.frame_current - clip.frame_start) * (clip.fps or scene_fps) / scene_fps + clip.frame_offset
    )
    frame = frames.get(index)
    if not frame or not frame.get("points"):
        return
    view = context.region.view2d

    def to_region(x, y):
        return view.view_to_region(x, height - y, clip=False)

    shader = gpu.shader.from_builtin("UNIFORM_COLOR")
    gpu.state.line_width_set(2.0)
    for name in ("outer", "inner"):
        pts = [to_region(x, y) for x, y in frame[name]] + [to_region(*frame[name][0])]
        batch = batch_for_shader(shader, "LINE_STRIP", {"pos": pts})
        shader.uniform_float("color", COLOURS[name])
        batch.draw(shader)
    occluded = set(frame.get("occluded", []))
    corrected = {c["point"] for c in frame.get("feedback", []) if c["action"] != "kept"} - occluded
    gpu.state.point_size_set(7.0)
    for colour, names in (
        (POINT, [n for n in frame["points"] if n not in corrected | occluded]),
        (CORRECTED, corrected),
        (OCCLUDED, occluded),
    ):
        if names:
            batch = batch_for_shader(
                shader, "POINTS", {"pos": [to_region(*frame["points"][n]) for n in names]}
            )
            shader.uniform_float("color", colour)
            batch.draw(shader)


def register():
    global _handle
    if bpy.app.background or _handle is not None:
        return
    _handle = bpy.types.SpaceClipEditor.draw_handler_add(_draw, (), "WINDOW", "POST_PIXEL")


def unregister():
    global _handle
    if _handle is not None:
        bpy.types.SpaceClipEditor.draw_handler_remove(_handle, "WINDOW")
        _handle = None
    _cache.clear()

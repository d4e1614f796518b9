"""The Blender extension, with the bpy module: built into a zip, validated by Blender's tool,
installed and enabled headless in a temporary user folder, its operators run on real clips,
the baked keys checked against the core, the exports validated, and disabled cleanly."""

import importlib.util
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import DEV, ROOT, validate_usd

pytest.importorskip("bpy", reason="the extension tests need the bpy module (pip install '.[test]')")

CHECK = r"""
import json, sys, time
import bpy
from bpy_extras import anim_utils

zip_path, out, clips = sys.argv[1], sys.argv[2], sys.argv[3:]
result = {"clips": []}
bpy.ops.wm.read_factory_settings(use_empty=True)
assert bpy.ops.extensions.package_install_files(
    filepath=zip_path, repo="user_default", enable_on_install=True) == {"FINISHED"}
module = "bl_ext.user_default.liptrack"
result["enabled"] = module in bpy.context.preferences.addons
result["registered"] = [hasattr(bpy.types.Scene, "liptrack"), hasattr(bpy.types, "LIPTRACK_OT_track"),
                        hasattr(bpy.types, "CLIP_PT_liptrack"), hasattr(bpy.types, "VIEW3D_PT_liptrack")]
scene = bpy.context.scene
settings = scene.liptrack
assert bpy.ops.liptrack.add_rig() == {"FINISHED"}
head = settings.target
result["materials"] = [s.material.name for s in head.material_slots]
for i, path in enumerate(clips):
    clip = bpy.data.movieclips.load(path)
    clip.frame_start = 10 + i
    # The scene at the clip's rate: one key per scene frame from frame_start.
    fps = clip.fps
    scene.render.fps, scene.render.fps_base = round(fps), round(fps) / fps
    settings.clip = clip
    assert bpy.ops.liptrack.track() == {"FINISHED"}
    t0 = time.perf_counter()
    assert bpy.ops.liptrack.bake() == {"FINISHED"}
    bake_s = time.perf_counter() - t0
    doc = json.loads(bpy.data.texts[f"liptrack {clip.name}.json"].as_string())
    bag = anim_utils.animdata_get_channelbag_for_assigned_slot(head.data.shape_keys.animation_data)
    curves = {}
    for fc in bag.fcurves:
        co = [0.0] * (2 * len(fc.keyframe_points))
        fc.keyframe_points.foreach_get("co", co)
        curves[fc.data_path.split('"')[1]] = co
    # What the face shows at scene frames, as Blender evaluates it.
    shown = {}
    for frame in (0, len(doc["frames"]) // 2, len(doc["frames"]) - 1):
        scene.frame_set(clip.frame_start + frame)
        shown[frame] = {k.name: k.value for k in head.data.shape_keys.key_blocks[1:]}
    assert bpy.ops.liptrack.write_tracks() == {"FINISHED"}
    tracks = {t.name: [(m.frame, tuple(m.co)) for m in t.markers] for t in clip.tracking.tracks}
    for suffix in ("usdc", "glb", "fap"):
        assert bpy.ops.liptrack.export(filepath=f"{out}/{clip.name}.{suffix}") == {"FINISHED"}
    assert bpy.ops.liptrack.camera() == {"FINISHED"}
    result["clips"].append({"name": clip.name, "frame_start": clip.frame_start, "frames": clip.frame_duration,
                            "fps": fps, "document": doc, "curves": curves, "shown": shown,
                            "tracks": tracks, "bake_s": bake_s, "camera": scene.camera.name})
# Live link: refused in background mode (no timers), one line; the FAPs of a frame drive the keys.
try:
    bpy.ops.liptrack.live_link()
    result["live_in_background"] = False
except RuntimeError as exc:  # an operator's ERROR report reaches Python as this
    result["live_in_background"] = "needs Blender's interface" in str(exc)
from bl_ext.user_default.liptrack import adapters as live_adapters
table = live_adapters.mapping(settings)
live_faps = {3: 300, 52: -300, 53: 120, 54: 120, 59: 40, 60: 40}
live_adapters.apply_faps(head, live_faps, table)
from liptrack.model.faps import FAP_NUMBERS
row = [[live_faps.get(n, 0) for n in FAP_NUMBERS]]
expected = dict(zip(table.names, table.apply(row, FAP_NUMBERS)[0].tolist()))
result["live_keys"] = [[head.data.shape_keys.key_blocks[n].value, expected[n]] for n in table.names]
# The neutral from chosen frames.
settings.calibration_start, settings.calibration_end = 2, 6
assert bpy.ops.liptrack.calibrate() == {"FINISHED"}
text = bpy.data.texts[f"liptrack {settings.clip.name}.json"].as_string()
result["calibrated"] = json.loads(text)["calibration"]["frames"]
settings.calibration_start = settings.calibration_end = -1
# Both ways: every frame looked at mirrored too, the same frames tracked, the points moved a little.
one_way = json.loads(bpy.data.texts[f"liptrack {settings.clip.name}.json"].as_string())
settings.both_ways = True
assert bpy.ops.liptrack.track() == {"FINISHED"}
both = json.loads(bpy.data.texts[f"liptrack {settings.clip.name}.json"].as_string())
settings.both_ways = False
result["both_ways"] = [
    [f.get("points", {}).get("outer_lower") for f in doc["frames"]] for doc in (one_way, both)
]
# Cancelling (ESC, or a frame limit: the same call on the job) keeps the frames done.
assert bpy.ops.liptrack.track(frames=25) == {"FINISHED"}
partial = json.loads(bpy.data.texts[f"liptrack {settings.clip.name}.json"].as_string())
result["partial"] = [len(partial["frames"]), partial.get("cancelled", False)]
assert bpy.ops.liptrack.clear() == {"FINISHED"}
result["cleared"] = head.data.shape_keys.animation_data is None
bpy.ops.preferences.addon_disable(module=module)
result["after_disable"] = [hasattr(bpy.types.Scene, "liptrack"), hasattr(bpy.types, "LIPTRACK_OT_track"),
                           hasattr(bpy.types, "CLIP_PT_liptrack"), hasattr(bpy.types, "VIEW3D_PT_liptrack"),
                           module in bpy.context.preferences.addons]
json.dump(result, open(f"{out}/result.json", "w"))
"""


@pytest.fixture(scope="module")
def extension(tmp_path_factory):
    spec = importlib.util.spec_from_file_location("build_extension", ROOT / "scripts" / "build_extension.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = tmp_path_factory.mktemp("extension")
    # The bundled wheels are downloaded once into build/ (kept between runs), then copied.
    cache = ROOT / "build" / "wheels-cache"
    cache.mkdir(parents=True, exist_ok=True)
    (out / "wheels-cache").symlink_to(cache, target_is_directory=True)
    zips = module.build(out, ["linux-x64"])
    return module, zips


@pytest.fixture(scope="module")
def in_blender(extension, carphone, tmp_path_factory):
    _, zips = extension
    out = tmp_path_factory.mktemp("blender")
    clips = [str(carphone)]
    if (DEV / "grid_bbaf2n.mpg").exists():
        clips.append(str(DEV / "grid_bbaf2n.mpg"))
    script = out / "check.py"
    script.write_text(CHECK)
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(out / "user")}
    proc = subprocess.run(
        [sys.executable, str(script), str(zips[0]), str(out), *clips],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((out / "result.json").read_text()), out


def test_zip_validates_and_bundles_opencv_and_numba_not_numpy(extension):
    module, zips = extension
    import zipfile

    assert [z.name for z in zips] == ["liptrack-0.1.0-linux_x64.zip"]
    names = zipfile.ZipFile(zips[0]).namelist()
    wheels = [n for n in names if n.startswith("wheels/")]
    assert any("opencv_python_headless" in n and "manylinux" in n for n in wheels)
    # The compiled loops' compiler, for Blender's Python (CPython 3.11).
    assert any(n.startswith("wheels/numba-") and "cp311" in n and "manylinux" in n for n in wheels)
    assert any(n.startswith("wheels/llvmlite-") and "cp311" in n and "manylinux" in n for n in wheels)
    assert any(n.startswith("wheels/liptrack-") for n in wheels)
    assert not any("numpy" in n for n in wheels)
    assert "blender_manifest.toml" in names and "rigs/default_head.usdc" in names
    tool = module.extension_tool()
    proc = subprocess.run(
        [sys.executable, str(tool), "validate", str(zips[0])], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    manifest = zipfile.ZipFile(zips[0]).read("blender_manifest.toml").decode()
    assert 'license = ["SPDX:GPL-3.0-or-later"]' in manifest and 'platforms = ["linux-x64"]' in manifest


def test_installed_extension_registers_and_unregisters(in_blender):
    result, _ = in_blender
    assert result["enabled"] and all(result["registered"])
    assert {"skin", "lips", "teeth"} <= set(result["materials"])
    assert not any(result["after_disable"])  # everything gone once disabled
    assert result["cleared"]


def test_baked_keys_are_the_core_weights_at_the_clip_frames(in_blender):
    result, _ = in_blender
    for clip in result["clips"]:
        doc = clip["document"]
        assert len(doc["frames"]) == clip["frames"]
        weights = np.array([[f["weights"][n] for n in doc["frames"][0]["weights"]] for f in doc["frames"]])
        for k, name in enumerate(doc["frames"][0]["weights"]):
            co = np.array(clip["curves"][name]).reshape(-1, 2)
            assert len(co) == clip["frames"], name  # a key per clip frame
            np.testing.assert_allclose(co[:, 0], clip["frame_start"] + np.arange(clip["frames"]), atol=1e-3)
            np.testing.assert_allclose(co[:, 1], weights[:, k], atol=1e-6, err_msg=name)
        for frame, values in clip["shown"].items():
            row = doc["frames"][int(frame)]["weights"]
            for name, value in row.items():
                assert abs(values[name] - value) < 1e-4, (clip["name"], frame, name)
        # The feedback loop ran with Blender's BVH caster and camera.
        assert doc["feedback"]["enabled"] and doc["feedback"]["camera"]["alignment_rms_px"] < 1.5
        assert clip["camera"] == "Liptrack camera"


def test_two_d_tracks_follow_the_control_points(in_blender):
    result, _ = in_blender
    clip = result["clips"][0]
    doc = clip["document"]
    track = clip["tracks"]["liptrack outer_lower"]
    markers = {frame: co for frame, co in track}
    for f in doc["frames"][::17]:
        if f.get("points"):
            x, y = f["points"]["outer_lower"]
            co = markers[clip["frame_start"] + f["frame"]]
            assert abs(co[0] - x / doc["width"]) < 1e-4 and abs(co[1] - (1 - y / doc["height"])) < 1e-4


def test_cancelled_tracking_keeps_the_frames_done(in_blender):
    result, _ = in_blender
    assert result["partial"] == [25, True]


def test_both_ways_in_blender_tracks_the_same_frames_a_little_differently(in_blender):
    """The panel's "Both ways" (RunOptions.both_ways): every frame found again, each outer lower
    point within a few pixels of the one-way track's, not all the same."""
    result, _ = in_blender
    one_way, both = result["both_ways"]
    assert len(one_way) == len(both) and [p is None for p in one_way] == [p is None for p in both]
    moves = [np.hypot(a[0] - b[0], a[1] - b[1]) for a, b in zip(one_way, both, strict=True) if a and b]
    assert 0.0 < np.median(moves) < 3.0 and max(moves) < 15.0, (np.median(moves), max(moves))


def test_live_link_drives_the_keys_and_needs_the_interface(in_blender):
    result, _ = in_blender
    assert result["live_in_background"]
    got, expected = np.array(result["live_keys"]).T
    np.testing.assert_allclose(got, expected, atol=1e-6)
    assert expected.max() > 0.2


def test_calibrate_operator_takes_the_chosen_frames(in_blender):
    result, _ = in_blender
    assert result["calibrated"] == [2, 6]


def test_exported_files_validate(in_blender, gltf_validate):

    from liptrack.io.export import gltf_weights, read_glb
    from liptrack.io.fapfile import read_fap

    result, out = in_blender
    for clip in result["clips"]:
        _, errors = validate_usd(out / f"{clip['name']}.usdc")
        assert errors == []
        report = gltf_validate(out / f"{clip['name']}.glb")["issues"]
        assert report["numErrors"] == 0 and report["numWarnings"] == 0
        times, _ = gltf_weights(*read_glb(out / f"{clip['name']}.glb"))
        assert len(times) == clip["frames"]
        assert read_fap(out / f"{clip['name']}.fap").frame_count == clip["frames"]


def test_headless_bake_script(carphone, tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "bake.py"),
            "--clip",
            str(carphone),
            "--out",
            str(tmp_path / "baked.blend"),
            "--out",
            str(tmp_path / "baked.glb"),
            "--frame-start",
            "5",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "baked.blend").stat().st_size > 0 and (tmp_path / "baked.glb").stat().st_size > 0
    check = (
        "import bpy, json\n"
        f"bpy.ops.wm.open_mainfile(filepath={str(tmp_path / 'baked.blend')!r})\n"
        "from bpy_extras import anim_utils\n"
        "head = next(o for o in bpy.data.objects if o.type == 'MESH' and o.data.shape_keys)\n"
        "bag = anim_utils.animdata_get_channelbag_for_assigned_slot(head.data.shape_keys.animation_data)\n"
        "print('RESULT ' + json.dumps({'curves': len(bag.fcurves),\n"
        "    'keys': sorted({len(fc.keyframe_points) for fc in bag.fcurves}),\n"
        "    'first': min(fc.keyframe_points[0].co[0] for fc in bag.fcurves),\n"
        "    'start': bpy.context.scene.frame_start, 'end': bpy.context.scene.frame_end}))\n"
    )
    proc = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(next(x for x in proc.stdout.splitlines() if x.startswith("RESULT"))[7:])
    assert got == {"curves": 45, "keys": [120], "first": 5.0, "start": 5, "end": 124}
    bad = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "bake.py"),
            "--clip",
            str(tmp_path / "none.mp4"),
            "--out",
            "x.blend",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode != 0 and "no such file" in bad.stderr and "Traceback" not in bad.stderr

"""liptrack bake: USD, glTF, .fap, JSON and CSV, checked by the formats' own tools
(pxr.UsdValidation and UsdSkel's blend-shape query, the Khronos glTF validator) and
read back into Blender with the bpy module."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import validate_usd

from liptrack.app.bake import bake
from liptrack.app.cli import main
from liptrack.app.session import RunOptions
from liptrack.io.export import Animation, gltf_weights, read_glb, write_gltf, write_usd
from liptrack.io.fapfile import read_fap
from liptrack.io.footage import open_footage
from liptrack.model.faps import FAP_NUMBERS, AnimationParams
from liptrack.model.retarget import Channel, Mapping, load_mapping
from liptrack.model.rig import Rig, load_rig, write_rig
from liptrack.names import POINT_NAMES

OUTPUTS = ("usdc", "usda", "usd", "glb", "gltf", "fap", "json", "csv")


@pytest.fixture(scope="module")
def rig():
    return load_rig()


@pytest.fixture(scope="module")
def baked(carphone, tmp_path_factory):
    out = tmp_path_factory.mktemp("bake")
    files = {kind: out / f"carphone.{kind}" for kind in OUTPUTS}
    run = bake(open_footage(carphone), list(files.values()), preview=out / "preview.png")
    return run, files, out


def test_bake_writes_every_file(baked, carphone):
    run, files, out = baked
    assert all(p.exists() and p.stat().st_size > 0 for p in files.values())
    assert (out / "preview.png").exists()
    # .usda: the animation as text over the rig in a binary sublayer beside it.
    text = files["usda"].read_text()
    assert text.startswith("#usda") and "@./carphone.rig.usdc@" in text and "SkelAnimation" in text
    assert (out / "carphone.rig.usdc").stat().st_size > files["usda"].stat().st_size
    assert not list(out.glob(".*part*"))  # no temporary left
    footage = open_footage(carphone)
    assert run.animation.frame_count == footage.frame_count and run.animation.fps == pytest.approx(
        footage.fps
    )
    doc = json.loads(files["json"].read_text())
    assert doc["feedback"]["enabled"] and len(doc["frames"]) == footage.frame_count
    assert read_fap(files["fap"]).frame_count == footage.frame_count


@pytest.mark.parametrize("kind", ["usdc", "usda", "usd"])
def test_usd_validates_and_reads_back(baked, rig, kind):
    from pxr import Usd, UsdGeom, UsdSkel

    run, files, _ = baked
    count, errors = validate_usd(files[kind])
    assert count >= 20 and errors == []
    stage = Usd.Stage.Open(str(files[kind]))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetDefaultPrim().GetName() == "Head"
    anim = run.animation
    assert stage.GetTimeCodesPerSecond() == pytest.approx(anim.fps)
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, anim.frame_count - 1)
    # UsdSkel's own evaluation of the blend shapes, at several times, against the loader's.
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetDefaultPrim())
    cache.Populate(root, Usd.TraverseInstanceProxies())
    binding = cache.ComputeSkelBindings(root, Usd.TraverseInstanceProxies())[0]
    query = cache.GetSkelQuery(binding.GetSkeleton())
    target = binding.GetSkinningTargets()[0]
    blend = UsdSkel.BlendShapeQuery(UsdSkel.BindingAPI(target.GetPrim()))
    mesh = UsdGeom.Mesh(target.GetPrim())
    order = query.GetAnimQuery().GetBlendShapeOrder()
    mapper = target.GetBlendShapeMapper()
    for frame in (0, anim.frame_count // 3, anim.frame_count // 2, anim.frame_count - 1):
        time = Usd.TimeCode(frame)
        weights = query.GetAnimQuery().ComputeBlendShapeWeights(time)
        assert list(order) == anim.names
        np.testing.assert_allclose(np.array(weights), anim.weights[frame], atol=1e-6)
        mapped = mapper.Remap(weights)
        sub_weights, shape_indices, sub_indices = blend.ComputeSubShapeWeights(mapped)
        points = mesh.GetPointsAttr().Get(time)
        assert blend.ComputeDeformedPoints(
            sub_weights,
            shape_indices,
            sub_indices,
            blend.ComputeBlendShapePointIndices(),
            blend.ComputeSubShapePointOffsets(),
            points,
        )
        expected = rig.pose(dict(zip(anim.names, anim.weights[frame].tolist(), strict=True)))
        np.testing.assert_allclose(np.array(points), expected, atol=1e-5)


@pytest.mark.parametrize("kind", ["glb", "gltf"])
def test_gltf_validates_and_reads_back(baked, rig, gltf_validate, kind):
    run, files, _ = baked
    report = gltf_validate(files[kind])
    issues = report["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"][:5]
    anim = run.animation
    if kind == "glb":
        doc, data = read_glb(files[kind])
    else:
        import base64

        doc = json.loads(files[kind].read_text())
        data = base64.b64decode(doc["buffers"][0]["uri"].split(",", 1)[1])
    assert doc["meshes"][0]["extras"]["targetNames"] == rig.shape_names
    times, weights = gltf_weights(doc, data)
    np.testing.assert_allclose(times, np.arange(anim.frame_count) / anim.fps, atol=1e-6)
    column = {n: i for i, n in enumerate(anim.names)}
    for k, name in enumerate(rig.shape_names):
        expected = anim.weights[:, column[name]] if name in column else 0.0
        np.testing.assert_allclose(weights[:, k], expected, atol=1e-7)


def test_csv_has_points_and_faps(baked):
    run, files, _ = baked
    rows = list(csv.DictReader(files["csv"].open()))
    doc = run.track.document
    assert len(rows) == len(doc["frames"])
    for row, frame in zip(rows, doc["frames"], strict=True):
        assert int(row["frame"]) == frame["frame"] and row["status"] == frame["status"]
        if "points" in frame:
            assert float(row["outer_lower_y"]) == frame["points"]["outer_lower"][1]
        assert int(row["fap3"]) == frame["faps"]["3"]
    assert list(rows[0]) == ["frame", "time", "status"] + [f"{n}_{a}" for n in POINT_NAMES for a in "xy"] + [
        f"fap{n}" for n in FAP_NUMBERS
    ]


def _custom_rig(rig: Rig, path):
    """The default head with its keys renamed (a rig of someone else's naming) and a table
    that drives them."""
    rename = {n: "Mouth_" + n.split("_", 1)[1] for n in rig.shape_names}
    custom = Rig(**{**rig.__dict__, "shape_names": [rename[n] for n in rig.shape_names], "references": {}})
    write_rig(path, custom)
    table = load_mapping("default")
    mapping = Mapping("custom", {rename[n]: Channel(**c.__dict__) for n, c in table.channels.items()})
    return custom, mapping


def test_custom_rig_keeps_its_own_key_names(rig, carphone, tmp_path):
    custom, mapping = _custom_rig(rig, tmp_path / "custom.usda")
    table = tmp_path / "custom.map.json"
    from liptrack.model.retarget import write_mapping

    write_mapping(table, mapping)
    run = bake(
        open_footage(carphone),
        [tmp_path / "c.usdc", tmp_path / "c.glb"],
        rig_path=tmp_path / "custom.usda",
        options=RunOptions(animation=AnimationParams(mapping=str(table))),
    )
    from pxr import Usd, UsdSkel

    stage = Usd.Stage.Open(str(tmp_path / "c.usdc"))
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/Head/Speech"))
    assert list(anim.GetBlendShapesAttr().Get()) == list(mapping.names)
    assert all(n.startswith("Mouth_") for n in run.animation.names)
    doc, _ = read_glb(tmp_path / "c.glb")
    assert doc["meshes"][0]["extras"]["targetNames"] == custom.shape_names


def test_bad_bakes_are_one_clear_line(rig, carphone, tmp_path, capsys):
    custom_path = tmp_path / "custom.usda"
    _custom_rig(rig, custom_path)
    (tmp_path / "folder").mkdir()
    cases = {
        "unknown type": (["--out", tmp_path / "x.obj"], "unknown output type '.obj'"),
        "no suffix": (["--out", tmp_path / "x"], "unknown output type"),
        "rig lacks the keys": (
            ["--rig", custom_path, "--out", tmp_path / "x.usdc"],
            "has no shape keys named",
        ),
        "missing rig": (["--rig", tmp_path / "nope.usd", "--out", tmp_path / "x.usdc"], "no such rig file"),
        "unwritable": (["--out", tmp_path / "no_such_dir" / "x.usdc"], "does not exist"),
        "output is a folder": (["--out", tmp_path / "folder"], "is a folder"),
    }
    before = set(tmp_path.rglob("*"))
    for name, (args, message) in cases.items():
        code = main(["bake", str(carphone), *map(str, args), "-q"])
        err = capsys.readouterr().err
        lines = [line for line in err.splitlines() if line.strip()]
        assert code != 0, name
        assert len(lines) == 1 and lines[0].startswith("liptrack: ") and message in lines[0], (name, err)
    assert set(tmp_path.rglob("*")) == before  # nothing written, not even in part


def test_writers_take_an_animation_without_footage(rig, tmp_path):
    """1,000 frames through each writer (the speed is measured by scripts/benchmark_bake.py)."""
    mapping = load_mapping("default")
    weights = np.clip(np.random.default_rng(0).normal(0.2, 0.2, (1000, len(mapping.names))), 0, 1)
    anim = Animation(mapping.names, weights.astype(np.float32), 25.0)
    write_usd(tmp_path / "a.usdc", rig, anim)
    write_gltf(tmp_path / "a.glb", rig, anim)
    _, errors = validate_usd(tmp_path / "a.usdc")
    assert errors == []
    times, back = gltf_weights(*read_glb(tmp_path / "a.glb"))
    assert len(times) == 1000 and back.shape == (1000, len(rig.shape_names))


# -- Blender reads them back ---------------------------------------------------------------


BLENDER_CHECK = r"""
import json, sys
import bpy
from bpy_extras import anim_utils

path, kind, fps = sys.argv[1], sys.argv[2], float(sys.argv[3])
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
if kind == "usd":
    bpy.ops.wm.usd_import(filepath=path, set_frame_range=True)
else:
    bpy.ops.import_scene.gltf(filepath=path)
mesh = next(o for o in bpy.data.objects if o.type == "MESH" and o.data.shape_keys)
keys = mesh.data.shape_keys
bag = anim_utils.animdata_get_channelbag_for_assigned_slot(keys.animation_data)
curves = {}
for fc in bag.fcurves:
    name = fc.data_path.split('"')[1]
    co = [0.0] * (2 * len(fc.keyframe_points))
    fc.keyframe_points.foreach_get("co", co)
    curves[name] = co
print(json.dumps({"curves": curves, "fps": scene.render.fps / scene.render.fps_base,
                  "scene": [scene.frame_start, scene.frame_end]}))
"""


@pytest.mark.parametrize("kind", ["usdc", "usda", "glb"])
def test_blender_imports_the_animation(baked, tmp_path, kind):
    pytest.importorskip("bpy", reason="the Blender check needs the bpy module (pip install '.[test]')")
    run, files, _ = baked
    anim = run.animation
    script = tmp_path / "check.py"
    script.write_text(BLENDER_CHECK)
    proc = subprocess.run(
        [
            sys.executable,
            str(script),
            str(files[kind]),
            "gltf" if kind == "glb" else "usd",
            str(anim.fps),
            str(anim.frame_count),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    # Every frame's value, and the keys one footage frame apart at the scene's rate (USD:
    # time codes are frames at the stage's rate; glTF: seconds, placed at the scene's).
    rate = got["fps"] if kind == "glb" else anim.fps
    for k, name in enumerate(anim.names):
        co = np.array(got["curves"][name]).reshape(-1, 2)
        assert len(co) == anim.frame_count, name
        np.testing.assert_allclose(co[:, 1], anim.weights[:, k], atol=1e-4, err_msg=name)
        np.testing.assert_allclose(np.diff(co[:, 0]), rate / anim.fps, rtol=1e-3, err_msg=name)
    if kind != "glb":
        # The importer takes the stage's frame range (its rate stays in the stage's
        # timeCodesPerSecond, checked above: Blender leaves the scene's own).
        assert got["scene"] == [0, anim.frame_count - 1]


def test_the_bake_never_imports_bpy(carphone, tmp_path):
    code = (
        "import sys\n"
        "from liptrack.app.cli import main\n"
        f"assert main(['bake', {str(carphone)!r}, '--out', {str(tmp_path / 'a.usdc')!r}, '--out', "
        f"{str(tmp_path / 'a.glb')!r}, '-q']) == 0\n"
        "assert 'bpy' not in sys.modules, 'the bake imported bpy'\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-1000:]


def test_a_cancelled_bake_keeps_the_frames_done(carphone, tmp_path):
    calls = []

    def cancel():  # asked before each frame: stop after 40
        calls.append(1)
        return len(calls) > 40

    run = bake(
        open_footage(carphone), [tmp_path / "c.usdc", tmp_path / "c.glb", tmp_path / "c.json"], cancel=cancel
    )
    assert run.track.cancelled and run.animation.frame_count == 40
    from pxr import Usd

    assert Usd.Stage.Open(str(tmp_path / "c.usdc")).GetEndTimeCode() == 39
    times, _ = gltf_weights(*read_glb(tmp_path / "c.glb"))
    assert len(times) == 40
    assert json.loads((tmp_path / "c.json").read_text())["cancelled"] is True

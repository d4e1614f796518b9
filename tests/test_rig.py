"""The default rig: its USD file, the loader, the FAP keys, and the round trip through the tracker's
conversion (pose the rig with FAPs, project its feature points, convert them back)."""

import importlib.util
import os
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from liptrack.analysis.tracker import FEATURE_POINTS as CONTROL
from liptrack.analysis.tracker import FrameResult
from liptrack.model.calibration import calibrate
from liptrack.model.camera import front_camera
from liptrack.model.faps import FAP_NUMBERS, corner_names, points_to_faps
from liptrack.model.retarget import load_mapping
from liptrack.model.rig import DEFAULT_RIG, load_rig
from liptrack.names import POINT_NAMES


@pytest.fixture(scope="module")
def rig():
    return load_rig()


@pytest.fixture(scope="module")
def generator():
    spec = importlib.util.spec_from_file_location("generate_head", DEFAULT_RIG.parent / "generate_head.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def validation_errors(path):
    from pxr import Usd, UsdValidation

    registry = UsdValidation.ValidationRegistry()
    names = [
        m.name
        for m in registry.GetAllValidatorMetadata()
        if m.name != "usdUtilsValidators:RootPackageValidator" and "UsdzValidators" not in m.GetKeywords()
    ]
    validators = registry.GetOrLoadValidatorsByName(names)
    errors = UsdValidation.ValidationContext(validators).Validate(Usd.Stage.Open(str(path)))
    return [e for e in errors if e.GetType() == UsdValidation.ValidationErrorType.Error], len(names)


def test_rig_file_validates():
    errors, count = validation_errors(DEFAULT_RIG)
    assert count > 20
    assert not errors, [e.GetMessage() for e in errors]


def test_committed_rig_is_what_the_generator_builds(rig, generator):
    built = generator.build_head()
    np.testing.assert_allclose(rig.points, built.points, atol=1e-7)
    assert rig.shape_names == built.shape_names and rig.feature_points == built.feature_points
    for a, b in zip(rig.shape_offsets, built.shape_offsets, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-7)


def test_loader_poses_like_usdskel(rig):
    from pxr import Usd, UsdGeom, UsdSkel, Vt

    stage = Usd.Stage.Open(str(DEFAULT_RIG))
    mesh = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    query = UsdSkel.BlendShapeQuery(UsdSkel.BindingAPI(mesh))
    indices = query.ComputeBlendShapePointIndices()
    offsets = query.ComputeSubShapePointOffsets()
    rng = np.random.default_rng(0)
    for _ in range(3):
        w = rng.uniform(0, 0.6, len(rig.shape_names))
        sub_weights, shape_idx, sub_idx = query.ComputeSubShapeWeights(Vt.FloatArray(w.tolist()))
        points = Vt.Vec3fArray.FromNumpy(rig.points.copy())
        assert query.ComputeDeformedPoints(sub_weights, shape_idx, sub_idx, indices, offsets, points)
        posed = rig.pose(dict(zip(rig.shape_names, w, strict=True)))
        np.testing.assert_allclose(np.array(points), posed, atol=1e-6)


def test_a_part_of_the_rig_poses_as_the_whole_does_on_its_vertices(rig):
    """The ray caster poses only the vertices near the mouth: the part's pose is the whole
    pose's rows, to the last bit."""
    vertices = np.unique(np.flatnonzero(rig.points[:, 2] > np.median(rig.points[:, 2])))
    part = rig.vertices_only(vertices)
    weights = {name: 0.1 * (k % 7) - 0.2 for k, name in enumerate(rig.shape_names)}
    np.testing.assert_array_equal(part.pose(weights), rig.pose(weights)[vertices])
    assert part.face_counts.size == 0 and not part.feature_points


def test_head_geometry(rig):
    assert 5000 <= len(rig.points) <= 20000
    fp = rig.feature
    nose_tip = rig.points[np.argmin(rig.points[:, 1])]
    assert abs(nose_tip[0]) < 0.005 and fp("8.1")[2] < nose_tip[2] < fp("3.5")[2]  # faces -Y, Z up
    assert fp("8.3")[0] > 0 > fp("8.4")[0]  # the face's left is +X
    np.testing.assert_array_equal(fp("2.2"), fp("2.3"))  # neutral: lips closed
    fapu = rig.fapu
    assert 0.045 < fapu["MW"] < 0.06 and fapu["MNS"] == pytest.approx(0.40 * fapu["MW"], rel=1e-3)
    assert 0.055 < fapu["ES"] < 0.07 and 0.04 < fapu["ENS"] < 0.06
    for name in [f"2.{i}" for i in range(1, 10)] + [f"8.{i}" for i in range(1, 9)] + ["9.15", "3.5", "3.6"]:
        assert name in rig.feature_points
    materials = {m.name: m for m in rig.materials}
    assert set(materials) == {"skin", "lips", "teeth", "cavity", "eye_white", "iris"}
    assert sum(len(m.faces) for m in rig.materials) == len(rig.face_counts)  # every face, once
    assert materials["lips"].colour[0] > materials["lips"].colour[1] + 0.2  # red lips
    assert sum(materials["cavity"].colour) < 0.2 and sum(materials["teeth"].colour) > 2.0
    assert rig.colours is not None and rig.colours.shape == rig.points.shape


def test_keys_cover_the_mouth_faps_in_both_directions(rig):
    bidirectional = [4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 16, 17] + list(range(51, 61))
    for fap in bidirectional:
        for sign in ("pos", "neg"):
            assert any(n.startswith(f"fap{fap:02d}_") and n.endswith(sign) for n in rig.shape_names), (
                fap,
                sign,
            )
    assert "fap03_open_jaw" in rig.shape_names


def test_each_key_moves_its_feature_point_by_its_reference(rig, generator):
    fapu = rig.fapu
    for fap, (_, point, direction, _) in generator.KEYS.items():
        name = generator.key_name(fap) if fap == 3 else generator.key_name(fap, +1)
        ref = rig.references[name]
        unit = fapu[generator.FAPU_OF.get(fap, "MNS")] / 1024
        moved = rig.pose({name: 1.0})[rig.feature_points[point]] - rig.points[rig.feature_points[point]]
        if fap == 3:  # the jaw's rotation: the lower lip drops by R FAPU (and moves back a little)
            moved = rig.pose({name: 1.0})[rig.feature_points["8.2"]] - rig.feature("8.2")
            assert -moved[2] == pytest.approx(ref * unit, rel=1e-4)
            continue
        np.testing.assert_allclose(moved, np.array(direction) * ref * unit, atol=1e-7)


def test_opening_the_jaw_shows_teeth_and_cavity(rig):
    posed = rig.pose({"fap03_open_jaw": 0.5})
    mesh = trimesh.Trimesh(posed, rig.triangles(), process=False)
    gap = 0.5 * (posed[rig.feature_points["2.2"]] + posed[rig.feature_points["2.3"]])
    hits, _, tri = mesh.ray.intersects_location([gap + [0, -0.3, 0]], [[0, 1.0, 0]], multiple_hits=False)
    assert len(tri) == 1
    hit_colour = rig.colours[rig.triangles()[tri[0]]].mean(axis=0)
    assert hit_colour.sum() > 2.2 or hit_colour.sum() < 0.3  # teeth (white) or cavity (dark)
    closed = trimesh.Trimesh(rig.points, rig.triangles(), process=False)
    _, _, tri0 = closed.ray.intersects_location([gap + [0, -0.3, 0]], [[0, 1.0, 0]], multiple_hits=False)
    lips = rig.colours[rig.triangles()[tri0[0]]].mean(axis=0)
    assert lips[0] > lips[1] + 0.2  # closed: the ray meets the lips


def project_controls(rig, points, camera):
    pix, _ = camera.project(points[[rig.feature_points[CONTROL[n]] for n in POINT_NAMES]])
    return {n: tuple(p) for n, p in zip(POINT_NAMES, pix, strict=True)}


@pytest.mark.parametrize("fap", FAP_NUMBERS)
@pytest.mark.parametrize("value", [250.0, -250.0])
def test_round_trip_through_the_rig(rig, fap, value):
    if fap == 3 and value < 0:
        pytest.skip("open_jaw is unidirectional")
    camera = front_camera(rig.points, 1280, 960, distance=2.0, focal=5000)
    neutral = project_controls(rig, rig.points, camera)
    frame = FrameResult.from_json({"frame": 0, "status": "tracked", "points": neutral})
    cal = calibrate([frame])
    # What the tracker reports when the FAP's control point moves by `value` FAPU.
    from liptrack.model.faps import FAP_BY_NUMBER, face_vector

    spec = FAP_BY_NUMBER[fap]
    point = corner_names(False).get(spec.point, spec.point)
    unit = (cal.mns0 if spec.unit == "MNS" else cal.mw0) / 1024
    moved = dict(neutral)
    moved[point] = tuple(np.asarray(neutral[point]) + face_vector(spec.direction, False) * value * unit)
    expected = points_to_faps(moved, cal)
    # Drive the rig with those FAPs, look at it again, convert back.
    weights = load_mapping("default").weights(expected)
    measured = points_to_faps(project_controls(rig, rig.pose(weights), camera), cal)
    for n in FAP_NUMBERS:
        assert abs(measured[n] - expected[n]) <= max(6.0, 0.03 * abs(expected[n])), (n, measured, expected)


def _same_rig(a, b):
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.face_counts, b.face_counts)
    np.testing.assert_array_equal(a.face_indices, b.face_indices)
    np.testing.assert_array_equal(a.colours, b.colours)
    assert (a.shape_names, a.feature_points, a.references, a.name) == (
        b.shape_names,
        b.feature_points,
        b.references,
        b.name,
    )
    for x, y in zip(a.shape_indices + a.shape_offsets, b.shape_indices + b.shape_offsets, strict=True):
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(x, y)
    assert [(m.name, m.colour, m.roughness) for m in a.materials] == [
        (m.name, m.colour, m.roughness) for m in b.materials
    ]
    for m, n in zip(a.materials, b.materials, strict=True):
        np.testing.assert_array_equal(m.faces, n.faces)


def test_a_rig_read_before_comes_from_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LIPTRACK_CACHE_DIR", str(tmp_path / "cache"))
    first = load_rig()  # from USD (the cache is empty), then kept
    assert len(list((tmp_path / "cache" / "rigs").glob("*.npz"))) == 1
    _same_rig(load_rig(), first)  # from the cache (the next test: without pxr)


def test_a_changed_rig_file_is_read_again(tmp_path, monkeypatch):
    from liptrack.model.rig import write_rig

    monkeypatch.setenv("LIPTRACK_CACHE_DIR", str(tmp_path / "cache"))
    rig = load_rig()
    path = tmp_path / "head.usdc"
    write_rig(path, rig)
    assert np.array_equal(load_rig(path).points, rig.points)
    rig.points = rig.points + np.float32(0.01)
    write_rig(path, rig)  # the same name, other bytes
    np.testing.assert_array_equal(load_rig(path).points, rig.points)
    assert len(list((tmp_path / "cache" / "rigs").glob("*.npz"))) == 2


def test_a_rig_without_keys_or_materials_is_kept_too(tmp_path, monkeypatch):
    """The cache joins the keys' and materials' arrays end to end: none of either is a rig
    like any other."""
    from liptrack.model.rig import _cache_entry, _cached_rig, _keep_rig

    monkeypatch.setenv("LIPTRACK_CACHE_DIR", str(tmp_path / "cache"))
    bare = load_rig()
    bare.shape_names, bare.shape_indices, bare.shape_offsets, bare.materials = [], [], [], []
    entry = _cache_entry(b"a bare rig")
    _keep_rig(entry, bare)
    _same_rig(_cached_rig(entry), bare)


def test_a_damaged_or_unwritable_cache_is_no_error(tmp_path, monkeypatch):
    monkeypatch.setenv("LIPTRACK_CACHE_DIR", str(tmp_path / "cache"))
    good = load_rig()
    (entry,) = (tmp_path / "cache" / "rigs").glob("*.npz")
    entry.write_bytes(entry.read_bytes()[:5000])  # cut short
    _same_rig(load_rig(), good)
    _same_rig(load_rig(), good)  # and written again whole
    assert entry.stat().st_size > 5000
    (tmp_path / "blocked").write_text("a file where the cache folder would be")
    monkeypatch.setenv("LIPTRACK_CACHE_DIR", str(tmp_path / "blocked"))
    _same_rig(load_rig(), good)


def test_a_track_with_the_rig_cached_does_not_import_usd(tmp_path):
    env = {**os.environ, "LIPTRACK_CACHE_DIR": str(tmp_path)}
    code = (
        "import sys\n"
        "from liptrack.loop.feedback import FeedbackLoop\n"
        "FeedbackLoop(320, 240)\n"
        "print('pxr' in sys.modules)\n"
    )
    run = [sys.executable, "-c", code]
    said = [subprocess.run(run, env=env, capture_output=True, text=True) for _ in (0, 1)]
    assert [s.stdout.strip() for s in said] == ["True", "False"], [s.stderr for s in said]

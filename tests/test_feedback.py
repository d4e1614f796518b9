"""The feedback loop: camera alignment, the rig's lip curves, ray casting, and the check
and correction of points on a real Cycles render of the default rig."""

import copy
import json
from dataclasses import replace

import cv2
import numpy as np
import pytest

from liptrack.analysis.face import DETECTOR
from liptrack.analysis.tracker import FEATURE_POINTS, Tracker, TrackerParams
from liptrack.app.session import RunOptions, track_footage
from liptrack.bench.injected import KINDS, paint, window
from liptrack.bench.metrics import point_errors
from liptrack.bench.synthetic import FAILURES, inject_failure, render_camera
from liptrack.io.footage import open_footage
from liptrack.loop.feedback import FeedbackLoop, FeedbackParams, LipFeedback
from liptrack.model.camera import align_camera
from liptrack.model.lipmodel import CURVES, SAMPLES, LipModel, MeshCaster
from liptrack.model.rig import Rig, load_rig
from liptrack.names import ACTIONS, PAPER_POINTS, POINT_NAMES


@pytest.fixture(scope="module")
def rig():
    return load_rig()


# -- camera, model, caster (no bpy) ------------------------------------------------------


def test_align_camera_finds_the_render_camera(rig):
    camera = render_camera(rig)
    model = np.array([rig.feature(FEATURE_POINTS[n]) for n in POINT_NAMES])
    image, _ = camera.project(model)
    found, rms = align_camera(model, image, camera.width, camera.height, focal=camera.focal)
    assert rms < 1e-6 and np.allclose(found.position, camera.position, atol=1e-6)
    # Another focal length, a rolled and shifted face, selfie footage: still on the points.
    roll = np.radians(8)
    rot = np.array([[np.cos(roll), -np.sin(roll)], [np.sin(roll), np.cos(roll)]])
    moved = (image - camera.centre) @ rot.T + camera.centre + (12.0, -7.0)
    for points, mirrored in ((moved, False), (moved * (-1, 1) + (camera.width - 1, 0), True)):
        found, rms = align_camera(model, points, camera.width, camera.height, mirrored=mirrored)
        assert rms < 1.0
        projected, _ = found.project(model)
        assert np.abs(projected - points).max() < 1.5


def test_lip_curves_follow_the_rig(rig):
    model = LipModel.from_rig(rig)
    curves = model.neutral.reshape(4, SAMPLES, 3)
    mid = SAMPLES // 2
    # The curves run corner to corner through the lip feature points (within a millimetre,
    # 2 % of the mouth: the curves smooth the border's steps along the mesh grid).
    assert np.abs(curves[0, mid] - rig.feature("8.1")).max() < 1e-3
    assert np.abs(curves[1, mid] - rig.feature("8.2")).max() < 1e-3
    assert (
        abs(curves[0, 0, 0] - rig.feature("8.4")[0]) < 1e-3
        and abs(curves[0, -1, 0] - rig.feature("8.3")[0]) < 1e-3
    )
    # Opening the jaw lowers the lower curves, not the upper ones.
    weights = np.zeros((1, len(model.mapping.names)))
    weights[0, model.mapping.names.index("fap03_open_jaw")] = 0.5
    moved = model.posed(weights)[0].reshape(4, SAMPLES, 3) - curves
    lower, upper = CURVES.index("outer_lower"), CURVES.index("outer_upper")
    assert moved[lower, mid, 2] < -0.004 and abs(moved[upper, mid, 2]) < 0.001


def test_lip_curves_from_feature_points_without_materials(rig):
    bare = Rig(**{**rig.__dict__, "materials": []})
    model = LipModel.from_rig(bare)
    assert np.abs(model.neutral.reshape(4, SAMPLES, 3)[0, SAMPLES // 2] - rig.feature("8.1")).max() < 1e-3


def test_mesh_caster_agrees_with_trimesh(rig):
    import trimesh

    caster = MeshCaster(rig)
    camera = render_camera(rig)
    centre, _ = camera.project(rig.feature("2.2")[None])
    pixels = centre + np.random.default_rng(0).normal(0, 20, (60, 2))
    origins, directions = camera.rays(pixels)
    hits, parts = caster.cast({}, origins, directions)
    mesh = trimesh.Trimesh(rig.points, caster.triangles, process=False)
    where, rays, _ = mesh.ray.intersects_location(origins, directions, multiple_hits=False)
    expected = np.full(origins.shape, np.nan)
    expected[rays] = where
    np.testing.assert_allclose(hits, expected, atol=1e-9)
    assert {"lips", "skin"} <= set(parts)
    # Posed, the cast follows the keys: with the jaw open the middle of the mouth is dark.
    open_jaw = {"fap03_open_jaw": 0.8}
    slit, _ = camera.project(rig.feature("2.3")[None] + (0, 0, -0.004))
    _, part = caster.cast(open_jaw, *camera.rays(slit))
    assert part[0] in ("cavity", "teeth")


# -- the loop on the render ----------------------------------------------------------------


@pytest.fixture(scope="module")
def checked(rendered):
    """Every frame of the render tracked with and without the loop: (images, truth, with, without)."""
    video, truth_path = rendered
    truth = json.loads(truth_path.read_text())
    footage = open_footage(video)
    tracker = Tracker(fps=footage.fps)
    loop = FeedbackLoop(footage.width, footage.height)
    images, plain, looped = [], [], []
    for frame in footage:
        result = tracker.track(frame.image, frame.index, frame.time)
        images.append(frame.image)
        plain.append(copy.deepcopy(result))
        looped += loop.push(frame.image, result)
    looped += loop.finish()
    return images, truth, [r for _, r in looped], plain, loop


def test_loop_leaves_good_points_alone(checked):
    images, truth, looped, plain, loop = checked
    assert loop.feedback is not None and loop.feedback.alignment_rms < 1.5
    assert [r.frame for r in looped] == list(range(len(images)))  # in order, none lost
    for with_loop, without in zip(looped, plain, strict=True):
        assert [c.point for c in with_loop.feedback] == list(POINT_NAMES)
        errors = point_errors(without.points, truth["frames"][without.frame]["points"])
        for check in with_loop.feedback:
            if errors[check.point] < 6.0:  # a good point
                assert check.action == "kept", (with_loop.frame, check)
                assert with_loop.points[check.point] == without.points[check.point]


def _pushed(result, name: str, offset: float):
    """A copy of ``result`` with ``name`` moved vertically by ``offset`` pixels, and its
    contour with it (a smooth bump over the middle of the mouth)."""
    bad = copy.deepcopy(result)
    x, y = bad.points[name]
    bad.points[name] = (x, y + offset)
    poly = bad.outer if name.startswith("outer") else bad.inner
    n = (len(poly) + 2) // 2
    lower = np.zeros(len(poly), bool)
    lower[n:] = True
    part = lower if name.endswith("lower") else ~lower
    x0, x1 = poly[:, 0].min(), poly[:, 0].max()
    t = (poly[:, 0] - x0) / (x1 - x0)
    bump = np.clip(1 - ((t - 0.5) / 0.35) ** 2, 0, 1)
    poly[part, 1] += offset * bump[part]
    return bad


@pytest.mark.parametrize(
    "name, push", [("outer_lower", 0.3), ("outer_upper", -0.25), ("inner_lower", 0.3), ("inner_upper", -0.2)]
)
def test_a_point_pushed_off_the_lip_is_corrected(checked, name, push):
    images, truth, looped, plain, loop = checked
    frame = len(images) - 1
    true = truth["frames"][frame]["points"]
    width = np.hypot(*np.subtract(true["corner_right"], true["corner_left"]))
    bad = _pushed(plain[frame], name, push * width)
    assert point_errors(bad.points, true)[name] > 18
    report = {c.point: c for c in loop.feedback.check(images[frame], bad)}
    assert report[name].action in ("resegmented", "replaced")
    assert report[name].distance_mns > loop.params.threshold
    assert report[name].tracked is not None
    assert point_errors(bad.points, true)[name] < 7.0
    # The other points were good and stay where they were (but for the middle abscissa).
    for other in POINT_NAMES:
        if other != name:
            assert report[other].action == "kept"


def test_a_failure_after_a_trusted_frame_is_still_corrected(checked):
    # The previous frame trusted, then the point pushed off the lip: the correction moves it
    # back towards where that frame had it, so the jump rule lets it through.
    images, truth, looped, plain, loop = checked
    feedback = copy.deepcopy(loop.feedback)  # the module's loop keeps its own state
    frame = len(images) - 1
    feedback.check(images[frame - 1], copy.deepcopy(plain[frame - 1]))
    true = truth["frames"][frame]["points"]
    width = np.hypot(*np.subtract(true["corner_right"], true["corner_left"]))
    bad = _pushed(plain[frame], "outer_lower", 0.3 * width)
    report = {c.point: c for c in feedback.check(images[frame], bad)}
    assert report["outer_lower"].action in ("resegmented", "replaced"), report["outer_lower"].reason
    assert point_errors(bad.points, true)["outer_lower"] < 7.0


def _clip_looped(
    dev_data, name: str, frames: int, params: FeedbackParams, tracking: TrackerParams | None = None
):
    """A dev clip's first ``frames`` frames tracked (with ``tracking``'s parameters) with the
    loop: (results, reference points by frame)."""
    video = dev_data / "clips" / f"{name}.mp4"
    reference = json.loads((dev_data / "clips" / "reference" / f"{name}.dlib68.json").read_text())
    truth = {f["frame"]: f["points"] for f in reference["frames"] if f.get("points")}
    footage = open_footage(video)
    tracker = Tracker(tracking or TrackerParams(), fps=footage.fps)
    loop = FeedbackLoop(footage.width, footage.height, params)
    done = []
    for frame in footage:
        if frame.index == frames:
            break
        done += [r for _, r in loop.push(frame.image, tracker.track(frame.image, frame.index, frame.time))]
    done += [r for _, r in loop.finish()]
    return done, truth


def _yiranran_looped(dev_data, params: FeedbackParams):
    """yiranran_31's first 60 frames tracked with the loop."""
    return _clip_looped(dev_data, "yiranran_31", 60, params)


@pytest.fixture(scope="module")
def yiranran_looped(dev_data):
    return _yiranran_looped(dev_data, FeedbackParams())


def _kept_nearer_than_the_model(looped, words: str) -> None:
    """The points the loop kept for the reason ``words`` (at least three) are nearer the
    reference than the model's point."""
    done, truth = looped
    stayed = [(r, c) for r in done for c in r.feedback or () if words in c.reason]
    assert len(stayed) >= 3
    for r, c in stayed:
        assert c.action == "kept"
        kept = point_errors(r.points, truth[r.frame])[c.point]
        model = point_errors({**r.points, c.point: c.model}, truth[r.frame])[c.point]
        assert kept < model, (r.frame, c.point, kept, model)


def test_a_model_jumping_away_from_a_point_that_stays_is_not_followed(dev_data):
    # yiranran_31 opens its mouth early on and again about frame 45, and the model's lower
    # lip, calibrated on the closed neutral, rises away from the tracked one, which goes on
    # from where the frame before trusted it: the tracked point stays, and it is the one
    # nearer the reference. (The pixels' check, which comes first, keeps these points too:
    # it is off here, so that this rule is seen alone.)
    unchecked_edges = FeedbackParams(edge_skin=np.nan)  # NaN: no share is beyond it either way
    _kept_nearer_than_the_model(_yiranran_looped(dev_data, unchecked_edges), "would jump")


def test_an_outer_lip_point_is_not_pulled_in(yiranran_looped):
    # yiranran_31's neutral is tracked with thin lips, its lower lip is thick and lit in its
    # middle: the model's outer lower lip point lies inside the lip, and a zoomed re-run there
    # finds the light middle's edge. The pixels between it and the tracked point are not skin,
    # so the tracked point (on the lip's edge) stays, and it is the one nearer the reference.
    _kept_nearer_than_the_model(yiranran_looped, "lip between it and the tracked point")


def test_an_open_mouth_is_not_opened_further_across_lip(dev_data):
    # skyreels_driving_video_2's mouth is open from about frame 44, and the model puts its inner
    # lower point 13-23 % of the mouth width below the reference's, inside the lower lip. The
    # pixels between it and the tracked point are lip: the tracked point, on the lip's inner
    # edge, stays, and it is mostly the one nearer the reference (on frame 1 it is not). The
    # face's first look as YuNet gives it at its own size (not enlarged: DetectorParams.
    # max_enlarge), from which that speaker model is made; from the enlarged look's the model
    # seldom puts the point there (once in the first 150 frames). The case arises 6 times in
    # these frames (9 before the lips' middle followed the mouth's mirror axis, 10 before a
    # head its features could not follow was detected again).
    as_found = TrackerParams(detector=replace(DETECTOR, max_enlarge=1.0))
    done, truth = _clip_looped(dev_data, "skyreels_driving_video_2", 63, FeedbackParams(), as_found)
    nearer = []
    for r in done:
        for c in r.feedback or ():
            if "open an open mouth further" in c.reason:
                assert c.action == "kept" and c.point in ("inner_lower", "inner_upper")
                kept = point_errors(r.points, truth[r.frame])[c.point]
                model = point_errors({**r.points, c.point: c.model}, truth[r.frame])[c.point]
                nearer.append(kept < model)
    assert len(nearer) >= 5 and np.mean(nearer) >= 0.8, nearer


@pytest.mark.parametrize(
    ("clip", "believed"),
    [("tpsmm_driving", True), ("pcavs_00473", True), ("grid_lbax4n", False)],
)
def test_a_neutral_is_believed_when_its_lips_are_as_thick_as_real_lips(dev_data, clip, believed):
    # tpsmm's and pcavs_00473's neutral upper lips are tracked 0.07-0.08 of the mouth width thick,
    # half the rig's, and their references' are 0.07-0.11: real lips, believed (the rig's upper
    # lip is thicker than most speakers'). grid_lbax4n's neutral lower lip is tracked thicker
    # than nearly all real ones (0.39 of the mouth width; its reference's 0.20): doubtful, no point moved.
    video = next(
        p
        for p in (dev_data / f"{clip}.mpg", dev_data / f"{clip}.mp4", dev_data / "clips" / f"{clip}.mp4")
        if p.exists()
    )
    footage = open_footage(video)
    tracker = Tracker(fps=footage.fps)
    loop = FeedbackLoop(footage.width, footage.height)
    for frame in footage:
        loop.push(frame.image, tracker.track(frame.image, frame.index, frame.time))
        if loop.feedback is not None or frame.index > 60:
            break
    lips = loop.feedback
    assert lips is not None
    assert lips.correcting is believed, lips.notes


def test_a_doubted_neutral_is_measured_again_on_a_later_closed_mouth(dev_data):
    # grid_lbax4n's first closed frames are tracked with a lower lip 0.39 of the mouth width
    # thick (doubtful: no point moved); a later run of closed frames has real lips' thickness,
    # and the loop takes it as the neutral from then on. Its lips are nearer the reference's.
    reference = json.loads((dev_data / "reference" / "grid_lbax4n.dlib68.json").read_text())
    truth = {f["frame"]: f["points"] for f in reference["frames"] if f.get("points")}
    footage = open_footage(dev_data / "grid_lbax4n.mpg")
    tracker = Tracker(fps=footage.fps)
    loop = FeedbackLoop(footage.width, footage.height)
    models = []
    for frame in footage:
        loop.push(frame.image, tracker.track(frame.image, frame.index, frame.time))
        if loop.feedback is not None and (not models or models[-1] is not loop.feedback):
            models.append(loop.feedback)
    loop.finish()
    assert len(models) == 2, [m.notes for m in models]
    first, again = models
    assert not first.correcting and first.lips_doubted
    assert again.correcting and not again.lips_doubted
    assert again.calibration.frames[0] > first.calibration.frames[1]
    assert "measured again on frames" in again.notes[0]
    described = loop.describe()
    assert "measured again on frames" in described["notes"][0]
    assert described["calibration_frames"] == list(first.calibration.frames)  # the FAPs keep it
    assert described["model_frames"] == list(again.calibration.frames)

    def lower_lip(model):  # in mouth widths, the tracked neutral's and the reference's
        a, b = model.calibration.frames
        ref = [truth[f] for f in range(a, b + 1) if f in truth]
        width = np.median([np.hypot(*np.subtract(t["corner_right"], t["corner_left"])) for t in ref])
        thick = np.median([t["outer_lower"][1] - t["inner_lower"][1] for t in ref]) / width
        return model.neutral_thickness[1] / model.calibration.mw0, thick

    tracked, real = lower_lip(first)
    tracked_again, real_again = lower_lip(again)
    assert abs(tracked_again - real_again) < 0.5 * abs(tracked - real), (
        tracked,
        real,
        tracked_again,
        real_again,
    )


def test_a_bad_points_context_reads_the_pixels_and_the_models_part_where_it_decides(dev_data):
    # What is at a bad point picks the zoomed re-run's preset: a dark corner is a beard, a dark
    # inner point the gap between the teeth, a bright colourless spot at an inner point teeth
    # where the posed model has its mouth open there and a highlight where it has lip (a ray
    # cast into the rig says which). The ray is cast only where the answer depends on it.
    from liptrack.model.calibration import head_pose

    footage = open_footage(dev_data / "grid_bbaf2n.mpg")
    tracker = Tracker(fps=footage.fps)
    loop = FeedbackLoop(footage.width, footage.height)
    kept = {}
    for frame in footage:
        result = tracker.track(frame.image, frame.index, frame.time)
        kept[frame.index] = (frame.image, copy.deepcopy(result))
        loop.push(frame.image, result)
    lips = loop.feedback
    casts = []
    cast = lips.caster.cast

    def counted(*args):
        casts.append(args)
        return cast(*args)

    lips.caster.cast = counted

    def context(frame, name, paint=None, at=None):
        image, result = kept[frame]
        image, result = image.copy(), copy.deepcopy(result)
        if at is not None:
            result.points[name] = tuple(at)
        pose = head_pose(result, lips.calibration)
        u = lips.fit(result, pose).u
        x, y = (int(round(v)) for v in result.points[name])
        r = max(3, int(0.08 * result.mouth_width)) + 1
        if paint is not None:
            image[y - r : y + r + 1, x - r : x + r + 1] = paint
        casts.clear()
        found = lips._context(image, result, name, pose, u)
        return found, len(casts)

    bright, dark = (235, 235, 235), (8, 8, 8)
    # Frame 30: closed, every mid-lip point on the model's lips; frame 49: open (its inner
    # points 6 px apart), the model's cavity between them.
    assert context(30, "corner_left") == ("plain", 0)
    assert context(30, "corner_left", dark) == ("beard", 0)
    assert context(30, "inner_lower") == ("plain", 0)
    assert context(30, "inner_lower", dark) == ("dark_gap", 0)
    assert context(30, "inner_lower", bright) == ("highlight", 1)  # bright on the model's lip
    assert context(30, "outer_lower", bright) == ("highlight", 1)
    p = kept[49][1].points
    opening = 0.5 * (np.array(p["inner_upper"]) + np.array(p["inner_lower"]))
    assert context(49, "inner_upper", bright, at=opening) == ("teeth", 1)  # bright in the model's mouth


def test_a_believed_neutral_is_kept(dev_data):
    # tpsmm's first neutral has real lips: the loop keeps it through the clip's later closures.
    footage = open_footage(dev_data / "tpsmm_driving.mp4")
    tracker = Tracker(fps=footage.fps)
    loop = FeedbackLoop(footage.width, footage.height)
    models = set()
    for frame in footage:
        loop.push(frame.image, tracker.track(frame.image, frame.index, frame.time))
        if loop.feedback is not None:
            models.add(id(loop.feedback))
    loop.finish()
    assert len(models) == 1 and loop.feedback.correcting


def test_the_models_inner_upper_lip_lies_low_on_an_open_mouth(yiranran_looped):
    # The model keeps the neutral's upper lip thickness, and an opening mouth's upper lip thins:
    # on yiranran_31's open frames the model's inner upper point lies below the reference's
    # (so on each of the seven dev clips the loop corrects on, by 0.8-10.5 % of the mouth width
    # in the median), which is why the model's point never lowers the tracked one (check).
    done, truth = yiranran_looped
    below = []
    for r in done:
        t = truth.get(r.frame)
        if r.feedback is None or t is None:
            continue
        width = np.hypot(*np.subtract(t["corner_right"], t["corner_left"]))
        if t["inner_lower"][1] - t["inner_upper"][1] < 0.08 * width:
            continue  # closed
        model = {c.point: c.model for c in r.feedback}["inner_upper"]
        below.append((model[1] - t["inner_upper"][1]) / width)
    assert len(below) >= 20 and np.median(below) > 0.01, (len(below), np.median(below))


def test_a_point_that_cannot_be_found_again_is_replaced_by_the_model(checked):
    images, truth, looped, plain, loop = checked
    frame = len(images) - 1
    true = truth["frames"][frame]["points"]
    width = np.hypot(*np.subtract(true["corner_right"], true["corner_left"]))
    # The lower lip painted over with skin: no lip edge left to re-segment there.
    image = images[frame].copy()
    x, y = true["outer_lower"]
    skin = image[int(y + 0.3 * width), int(x)].tolist()
    cv2.ellipse(image, (int(x), int(y)), (int(0.22 * width), int(0.14 * width)), 0, 0, 360, skin, -1)
    bad = _pushed(plain[frame], "outer_lower", 0.3 * width)
    report = {c.point: c for c in loop.feedback.check(image, bad)}
    assert report["outer_lower"].action == "replaced"
    assert point_errors(bad.points, true)["outer_lower"] < 8.0


def test_a_model_off_the_face_corrects_nothing(checked):
    """The face's landmarks are evidence the model must agree with: the same pushed point as
    above, but with the landmarks moved away (as a head pose the similarity cannot follow would
    leave the model), is kept, the report saying why; a corner is not replaced by a model corner
    further from the face's detected corner than the tracked one."""
    images, truth, looped, plain, loop = checked
    frame = len(images) - 1
    true = truth["frames"][frame]["points"]
    width = np.hypot(*np.subtract(true["corner_right"], true["corner_left"]))
    bad = _pushed(plain[frame], "outer_lower", 0.3 * width)
    bad.landmarks = bad.landmarks + [0.0, 1.5 * width]  # the face, as the landmarks say, far below
    pushed = bad.points["outer_lower"]
    report = {c.point: c for c in loop.feedback.check(images[frame], bad)}
    assert all(c.action == "kept" for c in report.values())
    assert "the model is off the face" in report["outer_lower"].reason
    assert bad.points["outer_lower"] == pushed
    # A corner pushed out, with the face's detected corner put beyond it: the model's corner,
    # further from the face's than the tracked one, does not replace it.
    bad = copy.deepcopy(plain[frame])
    x, y = bad.points["corner_right"]
    bad.points["corner_right"] = (x + 0.25 * width, y)
    bad.landmarks = bad.landmarks.copy()
    bad.landmarks[4] = (x + 0.35 * width, y)
    report = {c.point: c for c in loop.feedback.check(images[frame], bad)}
    assert report["corner_right"].action == "kept"
    assert "further from the face's" in report["corner_right"].reason


def _outer_edge(outer: np.ndarray, lip: str) -> tuple[np.ndarray, np.ndarray]:
    """The outer contour's ``lip`` curve ("upper" or "lower") as abscissae in order and their
    ordinates, for np.interp."""
    n = (len(outer) + 2) // 2  # points of one outer curve; the lower curve runs back
    edge = outer[:n] if lip == "upper" else np.concatenate([outer[:1], outer[n:][::-1], outer[n - 1 : n]])
    order = np.argsort(edge[:, 0])
    return edge[order, 0], edge[order, 1]


def _inner_on_outer(result, lip: str):
    """A copy of ``result`` whose inner contour lies on the outer contour's ``lip`` edge
    ("upper" or "lower"): an inner snake that slid onto the lip's edge."""
    bad = copy.deepcopy(result)
    xs, ys = _outer_edge(bad.outer, lip)
    bad.inner[:, 1] = np.interp(bad.inner[:, 0], xs, ys)
    x, _ = bad.points["inner_upper"]
    bad.points["inner_upper"] = bad.points["inner_lower"] = (x, float(np.interp(x, xs, ys)))
    return bad


def test_an_inner_contour_on_the_lower_lip_gets_the_least_trust(checked):
    """The inner snake slid onto the lower lip's outer edge (its lower lip has no thickness
    left): its points get the least trust, so they cannot pull the model, and the good
    outer points stay. The same closed mouth with its real inner contour is trusted fully
    (a closed mouth's inner line is its best-measured part)."""
    from liptrack.model.calibration import head_pose

    images, truth, looped, plain, loop = checked
    frame = len(images) - 1
    lips = loop.feedback
    good = plain[frame]
    bad = _inner_on_outer(good, "lower")
    assert lips.fit(good, head_pose(good, lips.calibration)).trust["inner"] == 1.0
    assert lips.fit(bad, head_pose(bad, lips.calibration)).trust["inner"] == 0.5
    report = {c.point: c for c in lips.check(images[frame], bad)}
    for name in ("corner_left", "corner_right", "outer_upper", "outer_lower"):
        assert report[name].action == "kept", report[name]


def test_a_neutral_without_lip_thickness_corrects_nothing(rendered):
    """A neutral whose inner contour lay on the outer upper lip (a lip of no thickness) is no
    model of the speaker's lips: the loop checks, notes why, and corrects nothing."""
    video, _ = rendered
    footage = open_footage(video)
    tracker = Tracker(fps=footage.fps)
    loop = FeedbackLoop(footage.width, footage.height)
    out, last = [], None
    for frame in footage:
        result = tracker.track(frame.image, frame.index, frame.time)
        if frame.index < 12:  # the neutral's frames
            result = _inner_on_outer(result, "upper")
        last = (frame.image, copy.deepcopy(result))
        out += loop.push(frame.image, result)
    out += loop.finish()
    assert loop.feedback.checked == []
    assert any("no point is corrected" in note for note in loop.feedback.notes)
    assert all(r.status == "tracked" for _, r in out)
    image, result = last
    width = np.hypot(*np.subtract(result.points["corner_right"], result.points["corner_left"]))
    report = loop.feedback.check(image, _pushed(result, "outer_lower", 0.3 * width))
    assert all(c.action == "kept" for c in report)


def _thinner_upper_lip(result, share: float):
    """A copy of ``result`` whose inner upper curve is moved ``share`` of the way to the outer
    upper one: a neutral whose upper lip was read that much thinner than it is."""
    thin = copy.deepcopy(result)
    xs, ys = _outer_edge(thin.outer, "upper")
    n = (len(thin.outer) + 2) // 2  # points of one curve: the upper ones come first
    upper = thin.inner[:n]
    upper[:, 1] += share * (np.interp(upper[:, 0], xs, ys) - upper[:, 1])
    x, y = thin.points["inner_upper"]
    thin.points["inner_upper"] = (x, y + share * (float(np.interp(x, xs, ys)) - y))
    return thin


def test_a_neutral_with_a_doubtful_inner_contour_judges_but_corrects_nothing(rendered, checked):
    """A neutral whose upper lip reads half as thick as it is, beyond the lips the loop believes
    (here: upper lips of at least 0.09 of the mouth width; the rendered one is about 0.14): its
    inner contour is doubtful, and on the dev clips such a model's corrections put more right
    points wrong than wrong points right. The loop still judges the four outer points (a
    vanishing lip part can be occluded) but moves none: the lower lip pushed off the lip, which
    the loop with a good neutral corrects, is kept, the report saying why."""
    video, _ = rendered
    footage = open_footage(video)
    tracker = Tracker(fps=footage.fps)
    loop = FeedbackLoop(
        footage.width, footage.height, FeedbackParams(plausible_lips=((0.09, 0.3), (0.1, 0.3)))
    )
    for frame in footage:
        result = tracker.track(frame.image, frame.index, frame.time)
        if frame.index < 12:  # the neutral's frames
            result = _thinner_upper_lip(result, 0.5)
        loop.push(frame.image, result)
    loop.finish()
    lips = loop.feedback
    assert lips.checked == list(PAPER_POINTS) and not lips.correcting
    assert any("no point is corrected" in note for note in lips.notes)
    assert loop.describe()["correcting"] is False
    images, truth, _, plain, good_loop = checked
    frame = len(images) - 1
    true = truth["frames"][frame]["points"]
    width = np.hypot(*np.subtract(true["corner_right"], true["corner_left"]))
    pushed = _pushed(plain[frame], "outer_lower", 0.3 * width)
    corrected = {c.point: c for c in good_loop.feedback.check(images[frame], copy.deepcopy(pushed))}
    assert corrected["outer_lower"].action in ("resegmented", "replaced")
    report = {c.point: c for c in lips.check(images[frame], pushed)}
    assert all(c.action == "kept" for c in report.values())
    assert "beyond" in report["outer_lower"].reason
    assert "not corrected: the neutral's inner contour is doubtful" in report["outer_lower"].reason


def test_corrected_frames_in_the_track_file(rendered, tmp_path):
    video, truth_path = rendered
    truth = json.loads(truth_path.read_text())
    # A highlight on the lower lip from frame 11 on (after the neutral).
    footage = open_footage(video)
    broken = tmp_path / "highlight.mp4"
    writer = cv2.VideoWriter(
        str(broken), cv2.VideoWriter_fourcc(*"mp4v"), footage.fps, (footage.width, footage.height)
    )
    for frame in footage:
        writer.write(
            inject_failure(frame.image, truth["frames"][frame.index], "highlight", frame.index, neutral=11)
        )
    writer.release()
    on = track_footage(open_footage(broken)).document
    off = track_footage(open_footage(broken), RunOptions(feedback=FeedbackParams(enabled=False))).document
    assert off["feedback"] == {"enabled": False} and all("feedback" not in f for f in off["frames"])
    assert on["feedback"]["enabled"] and on["feedback"]["camera"]["alignment_rms_px"] < 1.5
    corrected = [f for f in on["frames"] if f["status"] == "corrected"]
    assert corrected and all(f["frame"] >= 11 for f in corrected)
    for f in on["frames"]:
        assert [c["point"] for c in f["feedback"]] == list(POINT_NAMES)
        for c in f["feedback"]:
            assert c["action"] in ACTIONS and c["distance_mns"] >= 0 and c["reason"]
            assert ("tracked" in c) == (c["action"] != "kept")

    # The loop brings the lower lip back: less error than without it.
    def lower_error(doc):
        return np.mean(
            [
                point_errors(f["points"], truth["frames"][f["frame"]]["points"])["outer_lower"]
                for f in doc["frames"][11:]
            ]
        )

    assert lower_error(on) < lower_error(off) - 3.0
    # Nothing else changes in the document's layout: the FAPs are there, from the corrected points.
    assert "calibration" in on and all("faps" in f for f in on["frames"])


def test_injected_failures_land_on_the_mouth(rig):
    image = np.full((288, 360, 3), 128, np.uint8)
    frame = {
        "points": {
            "corner_left": [150, 190],
            "corner_right": [210, 190],
            "outer_upper": [180, 182],
            "outer_lower": [180, 202],
            "inner_upper": [180, 188],
            "inner_lower": [180, 194],
        }
    }
    for name in FAILURES:
        painted = inject_failure(image, frame, name, 45)
        changed = np.argwhere(np.abs(painted.astype(int) - image).sum(axis=2) > 10)
        assert len(changed) > 20, name
        cy, cx = changed.mean(axis=0)
        assert 130 <= cx <= 225 and 175 <= cy <= 210, (name, cx, cy)
        np.testing.assert_array_equal(inject_failure(image, frame, name, 3), image)  # not in the neutral
    with pytest.raises(ValueError, match="unknown failure"):
        inject_failure(image, frame, "rain", 20)


# -- the loop on real footage: failures painted where the lips are -----------------------


def _loop_run(video, kind=None, reference=None):
    """``video`` tracked (a painted ``kind`` where ``reference`` puts the lips) through the
    loop: (results, loop)."""
    footage = open_footage(video)
    tracker = Tracker(fps=footage.fps)
    loop = FeedbackLoop(footage.width, footage.height)
    out = []
    for frame in footage:
        image = frame.image
        if kind is not None:
            image = paint(image, reference.get(frame.index, {}), kind, frame.index, footage.frame_count)
        out += [r for _, r in loop.push(image, tracker.track(image, frame.index, frame.time))]
    out += [r for _, r in loop.finish()]
    return out, loop


@pytest.fixture(scope="module")
def carphone_runs(carphone):
    """The carphone clip through the loop clean, and with a finger over the upper lip, a
    hand crossing the mouth and a highlight on the lower lip painted where the clean run's own
    track puts the lips."""
    clean, loop = _loop_run(carphone)
    reference = {r.frame: {"points": r.points} for r in clean if r.tracked}
    runs = {"clean": (clean, loop)}
    for kind in ("lip_occlusion", "hand", "highlight"):
        runs[kind] = _loop_run(carphone, kind, reference)
    return runs


def test_painted_failures_land_where_the_reference_puts_the_lips(carphone):
    footage = open_footage(carphone)
    frame = next(iter(footage))
    result = Tracker(fps=footage.fps).track(frame.image, 0, 0.0)
    reference = {"points": result.points}
    x0, y0, x1, y1 = result.bbox
    frames = 120
    for kind in KINDS:
        first, last = window(kind, frames)
        assert 0 < first < last <= frames, kind
        np.testing.assert_array_equal(paint(frame.image, reference, kind, first - 1, frames), frame.image)
        middle = (first + last) // 2  # the hand crosses the mouth: over it half way
        painted = paint(frame.image, reference, kind, middle, frames)
        changed = np.abs(painted.astype(int) - frame.image).sum(axis=2) > 12
        if kind == "teeth_gap":  # only in an open mouth
            assert not changed.any()
            p = dict(reference["points"])
            p["inner_lower"] = (p["inner_lower"][0], p["inner_upper"][1] + 6)
            painted = paint(frame.image, {"points": p}, kind, middle, frames)
            changed = np.abs(painted.astype(int) - frame.image).sum(axis=2) > 12
        assert changed.sum() > 10, kind
        if kind in ("lighting", "jpeg"):
            continue  # the whole frame
        ys, xs = np.nonzero(changed)
        margin = 0.6 * (x1 - x0)
        assert x0 - margin <= xs.mean() <= x1 + margin and y0 - margin <= ys.mean() <= y1 + margin, kind
    with pytest.raises(ValueError, match="unknown failure"):
        paint(frame.image, reference, "smudge", 50, frames)


def test_every_point_of_every_checked_frame_says_why(carphone_runs):
    results, loop = carphone_runs["clean"]
    checked = [r for r in results if r.feedback is not None]
    assert len(checked) > 0.8 * len(results)
    for r in checked:
        assert [c.point for c in r.feedback] == list(POINT_NAMES)
        for c in r.feedback:
            assert c.action in ACTIONS and c.reason, (r.frame, c)
            doc = c.to_json()
            assert doc["reason"] == c.reason and doc["action"] == c.action
            if c.action in ("resegmented", "replaced"):
                # Borne out by the evidence: nearer the model and the previous frame.
                assert "nearer the model and frame" in c.reason, c.reason
    # A point beyond its limit that is kept says why it was not found bad, never "within".
    for kind in carphone_runs:
        for r in carphone_runs[kind][0]:
            for c in r.feedback or ():
                verdict = c.reason.split(";")[0]
                if "(within" in verdict:
                    limit = float(verdict.rsplit("within ", 1)[1].rstrip(")"))
                    assert c.distance_mns <= limit + 0.005, (kind, r.frame, c.reason)
                elif "not bad:" in verdict:
                    assert c.action == "kept" or c.action == "occluded", c
    described = loop.describe()
    assert 0.0 <= described["confidence"] <= 1.0 and described["occlusion_judged"]


def test_a_rerun_taken_in_by_the_failure_confirms_nothing(carphone_runs):
    # A highlight painted on carphone's lower lip: the tracker's inner lower point stops at it,
    # and the zoomed re-run tuned for a highlight stops there too. Taken in as the tracker was,
    # it does not confirm the tracker: the model's point is taken, and it is nearer the clean
    # run's (measured: 8 such points, 23-26 % -> 2.5-11 % of the mouth width).
    clean = {r.frame: r.points for r in carphone_runs["clean"][0] if r.tracked}
    landed = [
        (r, c)
        for r in carphone_runs["highlight"][0]
        for c in r.feedback or ()
        if "(highlight) lands on the tracked point" in c.reason
    ]
    assert len(landed) >= 3
    for r, c in landed:
        assert c.action == "replaced", c.reason
        before = point_errors({c.point: c.tracked}, clean[r.frame])[c.point]
        after = point_errors(r.points, clean[r.frame])[c.point]
        assert after < before - 5.0, (r.frame, c.point, before, after)


def test_a_hidden_lip_is_occluded_held_and_tracked_again(carphone_runs):
    clean_occluded = {r.frame for r in carphone_runs["clean"][0] if r.occluded}
    assert len(clean_occluded) <= 0.05 * len(carphone_runs["clean"][0])  # clean lips are seen
    for kind in ("lip_occlusion", "hand"):
        results, _ = carphone_runs[kind]
        first, last = window(kind, 120)
        occluded = [r for r in results if r.occluded]
        inside = [r for r in occluded if first <= r.frame < last]
        assert inside, kind
        # Resumed when the lips show again: none in the frames just after the painting but
        # where the clean run had some. Further on the two runs' tracks part (carphone yawns
        # from frame 100, where the chain looks for the mouth afresh), so there the painted
        # run is held to the clean run's bound.
        stray = {r.frame for r in occluded} - set(range(first, last + 2)) - clean_occluded
        assert not {f for f in stray if f < last + 5}, (kind, sorted(stray))
        assert len(stray) <= 0.05 * len(results), (kind, sorted(stray))
        by_frame = {r.frame: r for r in results}
        if kind == "lip_occlusion":
            # The upper lip is the one hidden: its points are held on half the painted frames
            # or more (5 of 10, as before a mouth the face doubts was looked at mirrored too),
            # the lower lip's on few (1 of 10: where half the lips are hidden, the tracker's two
            # looks at the mouth the face doubts disagree, and their average can leave the lower
            # lip's pixels).
            held = [sum(name in r.occluded for r in inside) for name in POINT_NAMES]
            upper = max(held[POINT_NAMES.index(n)] for n in ("outer_upper", "inner_upper"))
            lower = max(held[POINT_NAMES.index(n)] for n in ("outer_lower", "inner_lower"))
            assert upper >= 0.5 * (last - first) and lower <= 0.2 * (last - first), held
        for r in inside:
            checks = {c.point: c for c in r.feedback}
            doc = r.to_json()
            assert doc["occluded"] == list(r.occluded)
            for name in r.occluded:
                assert checks[name].action == "occluded" and checks[name].tracked is not None
                assert "occluded" in checks[name].reason
            previous = by_frame.get(r.frame - 1)
            if previous is not None and previous.face_geometry == r.face_geometry:
                for name in r.occluded:  # held where the previous frame had it (the head still)
                    np.testing.assert_allclose(r.points[name], previous.points[name], atol=1e-6)


def test_a_speaker_model_from_a_scattered_neutral_corrects_nothing(carphone_runs):
    """A neutral whose frames disagree (a mouth that moved while calibrating) is a model the
    loop cannot trust: its confidence falls below the least, and no point is corrected."""
    results, loop = carphone_runs["clean"]
    feedback = loop.feedback
    first, last = feedback.calibration.frames
    neutral = [copy.deepcopy(r) for r in results if first <= r.frame <= last and r.tracked]
    assert len(neutral) >= 3
    rng = np.random.default_rng(1)
    for r in neutral:
        r.points = {n: tuple(np.add(xy, rng.normal(0, 0.5 * feedback.mns, 2))) for n, xy in r.points.items()}
    unsure = LipFeedback(
        feedback.model, feedback.calibration, neutral, 176, 144, feedback.params, caster=feedback.caster
    )
    assert unsure.confidence < feedback.params.min_confidence <= feedback.confidence
    assert unsure.checked == [] and any("confidence" in n for n in unsure.notes)
    frame = copy.deepcopy(results[60])
    frame.points["outer_lower"] = (frame.points["outer_lower"][0], frame.points["outer_lower"][1] + 6)
    assert all(c.action == "kept" for c in unsure.check(np.zeros((144, 176, 3), np.uint8), frame))


def test_frames_held_for_the_neutral_keep_only_the_rows_the_loop_reads(carphone, tmp_path, monkeypatch):
    """Without an overlay, a frame the loop holds back (until it has found the neutral) is kept
    as the rows about the mouth only, in an anonymous mapping whose other pages the system
    never backs with memory, and a frame it checks at once is the frame itself; the track is
    the one whole frames give (an overlay keeps them whole)."""
    import mmap

    from liptrack.app.session import TrackOutputs
    from liptrack.loop.feedback import ROWS_READ_MARGIN, rows_read

    def mapped(image):  # the buffer under the array (through numpy's and memoryview's links)
        while image is not None and not isinstance(image, mmap.mmap):
            image = image.base if isinstance(image, np.ndarray) else getattr(image, "obj", None)
        return image is not None

    held, applied = [], []  # (mapped?) of the frames held back, of every frame checked
    release, apply = FeedbackLoop._release, FeedbackLoop.apply

    def spy_release(self):
        held.extend(mapped(image) for image, _ in self._waiting)
        return release(self)

    def spy_apply(self, image, result):
        applied.append(mapped(image))
        return apply(self, image, result)

    monkeypatch.setattr(FeedbackLoop, "_release", spy_release)
    monkeypatch.setattr(FeedbackLoop, "apply", spy_apply)
    banded = track_footage(open_footage(carphone)).document
    assert held and all(held) and sum(applied) == len(held)  # the frames checked at once are whole
    held.clear()
    applied.clear()
    whole = track_footage(open_footage(carphone), outputs=TrackOutputs(overlay=tmp_path / "o.mp4")).document
    assert held and applied and not any(held) and not any(applied)
    assert banded["frames"] == whole["frames"]

    frame = next(iter(open_footage(carphone))).image
    result = Tracker().track(frame, 0, 0.0)
    out = rows_read(frame, result)
    x0, y0, x1, y1 = result.bbox
    margin = ROWS_READ_MARGIN * (x1 - x0)
    rows = np.arange(frame.shape[0])
    inside = (rows >= int(y0 - margin)) & (rows <= int(np.ceil(y1 + margin)))
    assert np.array_equal(out[inside], frame[inside]) and not out[~inside].any()
    assert inside.sum() < len(rows)  # this small clip's band still leaves rows out

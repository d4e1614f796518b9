"""The whole chain and the snakes on drawn mouths with known contours."""

from dataclasses import replace

import cv2
import numpy as np
import pytest
from conftest import drawn_mouth, face_box_for

from liptrack.analysis.face import MouthPrior, detect_face
from liptrack.analysis.lux import lux
from liptrack.analysis.snake import (
    Contour,
    SnakeParams,
    converge_outer,
    converge_pair,
    drop_outer_lower,
    edge_potentials,
    gradient_maps,
    initial_outer,
    lift_outer_upper,
)
from liptrack.analysis.tracker import (
    POINT_NAMES,
    Tracker,
    TrackerParams,
    _line_between_lips,
    _lip_below_opening,
    _lip_thickness,
    _middle_third,
    _teeth_above,
)
from liptrack.errors import AnalysisError
from liptrack.io.footage import open_footage

#: The face of the default drawn mouth (no detector finds one on plain skin).
FACE = face_box_for(drawn_mouth()[1])


def errors(result, truth):
    return {n: float(np.hypot(*np.subtract(result.points[n], truth[n]))) for n in POINT_NAMES}


def test_closed_mouth_points_within_two_pixels():
    img, truth = drawn_mouth()
    result = Tracker(TrackerParams(face=FACE)).track(img)
    assert result.tracked, result.reason
    err = errors(result, truth)
    assert max(err.values()) < 2.0, err


def test_open_mouth_is_one_mouth_with_an_inner_contour():
    img, truth = drawn_mouth(opening=6)
    result = Tracker(TrackerParams(face=FACE)).track(img)
    assert result.tracked, result.reason
    err = errors(result, truth)
    # Both lips are found (not only the lower one) and the cavity opens the inner contour.
    assert err["corner_left"] < 3 and err["corner_right"] < 3, err
    assert err["inner_upper"] < 3 and err["inner_lower"] < 3, err
    assert result.points["inner_lower"][1] - result.points["inner_upper"][1] > 8


def test_a_result_mirrored_twice_is_itself_and_keeps_its_sides_named_by_the_image():
    img, truth = drawn_mouth(opening=6, centre=(150, 190))
    result = Tracker(TrackerParams(face=face_box_for(truth))).track(img)
    assert result.tracked, result.reason
    width = img.shape[1]
    once = result.mirrored(width)
    assert once.points["corner_left"][0] < once.points["corner_right"][0]
    assert once.points["corner_left"][0] == pytest.approx(width - 1 - result.points["corner_right"][0])
    # The contour starts at the left corner again, upper curve first.
    assert np.allclose(once.outer[0], once.points["corner_left"], atol=1.0)
    assert once.outer[1, 1] < once.outer[-1, 1]  # upper curve above the lower one
    assert once.landmarks[3, 0] < once.landmarks[4, 0] and once.bbox[0] < once.bbox[2]
    twice = once.mirrored(width)
    for name in POINT_NAMES:
        assert twice.points[name] == pytest.approx(result.points[name])
    for field in ("outer", "inner", "landmarks"):
        np.testing.assert_allclose(getattr(twice, field), getattr(result, field))
    assert twice.bbox == pytest.approx(result.bbox) and twice.face == result.face


def test_a_still_is_looked_at_both_ways_and_a_mirrored_still_gives_the_mirrored_mouth():
    img, truth = drawn_mouth(opening=6, centre=(150, 190))
    face = face_box_for(truth)
    tracker = Tracker(TrackerParams(face=face))
    still = tracker.track_still(img)
    assert still.tracked, still.reason
    assert max(errors(still, truth).values()) < 3.0, errors(still, truth)
    width = img.shape[1]
    mirrored_face = (width - face[0] - face[2], *face[1:])
    seen = Tracker(TrackerParams(face=mirrored_face)).track_still(np.ascontiguousarray(img[:, ::-1]))
    back = seen.mirrored(width)
    for name in POINT_NAMES:
        assert np.hypot(*np.subtract(back.points[name], still.points[name])) < 0.5, name
    # Nothing is carried from one still to the next.
    assert tracker.track_still(img).points == still.points


def test_a_first_sight_is_looked_at_mirrored_too_and_a_tracked_frame_is_not():
    """A shot's first mouth is also looked at mirrored (its timings say so) and lies within a
    pixel of the mouth found once; the next frame, tracked, is looked at once; a tracker with
    TrackerParams.mirrored_looks off, and the mirrored look itself, never look twice."""
    img, truth = drawn_mouth(opening=4)
    tracker = Tracker(TrackerParams(face=FACE))
    first, second = tracker.track(img), tracker.track(img)
    assert first.tracked and second.tracked
    assert any(k.startswith("mirrored ") for k in first.timings)
    assert not any(k.startswith("mirrored ") for k in second.timings)
    once = Tracker(TrackerParams(face=FACE, mirrored_looks=False)).track(img)
    assert not any(k.startswith("mirrored ") for k in once.timings)
    for name in POINT_NAMES:
        assert np.hypot(*np.subtract(first.points[name], once.points[name])) < 1.0, name
    assert tracker.mirrored(img.shape[1]).params.mirrored_looks is False


def test_a_tracked_mouth_the_face_doubts_is_looked_at_mirrored_without_a_detection():
    """A face box a little low puts the landmarks' mouth 1-1.5 spreads from the drawn one
    (PriorParams.mirror_deviation 1.0 < it < accept_deviation): the tracked frame is looked
    at mirrored too, by a tracker that starts from the followed face (no detection of its
    own), and the two looks' mouth stays on the drawn one."""
    img, truth = drawn_mouth(opening=4)
    x, y, w, h = FACE
    tracker = Tracker(TrackerParams(face=(x, y + 6, w, h)))
    tracker.track(img)
    second = tracker.track(img)
    assert second.tracked and tracker._prior.deviation(second.points) > 1.0
    assert "mirrored lux" in second.timings and "mirrored detection" not in second.timings
    assert max(errors(second, truth).values()) < 2.0
    near = Tracker(TrackerParams(face=FACE))
    near.track(img)
    assert not any(k.startswith("mirrored ") for k in near.track(img).timings)


def test_two_looks_at_a_frame_are_averaged_the_nearer_the_face_weighing_more():
    """Tracker._blend_looks (a first sight's first and zoomed looks, a frame's two ways): two
    mouths the face agrees with are averaged; one far from where the landmarks put the lips
    gives way to the other."""
    import copy

    img, truth = drawn_mouth()
    tracker = Tracker(TrackerParams(face=FACE))
    result = tracker.track(img)
    assert result.tracked, result.reason
    width = result.mouth_width

    def moved(dx, dy):
        other = copy.deepcopy(result)
        other.points = {n: (x + dx, y + dy) for n, (x, y) in result.points.items()}
        other.outer, other.inner = other.outer + (dx, dy), other.inner + (dx, dy)
        return other

    near, far = copy.deepcopy(result), copy.deepcopy(result)
    tracker._blend_looks(near, moved(2.0, 0.0))
    tracker._blend_looks(far, moved(0.0, 0.6 * width))
    for name in POINT_NAMES:
        assert near.points[name][0] == pytest.approx(result.points[name][0] + 1.0, abs=0.1)
        assert 0.0 <= far.points[name][1] - result.points[name][1] < 0.05 * width
    np.testing.assert_allclose(near.outer, result.outer + (1.0, 0.0), atol=0.1)


def test_outer_snake_converges_from_a_perturbed_start():
    img, truth = drawn_mouth()
    luminance, hue, _ = lux(img)
    maps = edge_potentials(*gradient_maps(hue, luminance, 1.5), SnakeParams())
    n = 16
    left, right = truth["corner_left"], truth["corner_right"]
    xs = np.linspace(left[0], right[0], n)
    t = np.linspace(-1, 1, n)
    true_up = 190 - 14 * (1 - t**2)
    true_lo = 190 + 16 * (1 - t**2)
    # Start 4 pixels off, in opposite directions, with flat profiles.
    start = initial_outer(left, right, true_up + 4, true_lo - 4, int(xs[0]), n)
    start.xs = xs
    start.upper = true_up + 4 * (1 - t**2)
    start.lower = true_lo - 4 * (1 - t**2)
    contour, iterations = converge_outer(start, maps, 190.0, SnakeParams())
    assert np.abs(contour.upper - true_up)[1:-1].max() < 1.5
    assert np.abs(contour.lower - true_lo)[1:-1].max() < 1.5
    assert contour.upper[0] == pytest.approx(left[1]) and contour.lower[-1] == pytest.approx(right[1])
    assert iterations < 2 * SnakeParams().iterations


def test_tracking_follows_a_moving_mouth_and_reacquires_after_loss():
    tracker = Tracker(TrackerParams(face=FACE))
    blank = np.empty((288, 360, 3), np.uint8)
    blank[:] = (120, 150, 205)
    results = []
    for i, dx in enumerate([0, 2, 4, 6, None, 6, 8]):
        if dx is None:
            results.append(tracker.track(blank, i))
            continue
        img, truth = drawn_mouth(centre=(180 + dx, 190), seed=i)
        r = tracker.track(img, i)
        assert r.tracked, (i, r.reason)
        assert max(errors(r, truth).values()) < 2.5
        results.append(r)
    lost = results[4]
    assert lost.status == "lost" and lost.reason and lost.points is None
    assert [r.frame for r in results] == list(range(7))


@pytest.mark.parametrize(
    "frame, reason",
    [
        (np.zeros((100, 100), np.uint8), "colour"),
        (np.zeros((40, 40, 3), np.uint8), "smaller than 64"),
        (np.zeros((100, 100, 3), np.float32), "float32; the tracker takes 8-bit BGR"),
        (None, "not an image array"),
        (np.zeros((100, 100, 4), np.uint8), "without alpha: frame[..., :3]"),
        (np.zeros((2, 100, 100, 3), np.uint8), "takes (height, width, 3) BGR"),
        (np.full((100, 100, 3), 128, np.uint8), "greyscale"),
    ],
)
def test_bad_frames_are_lost_with_a_reason(frame, reason):
    result = Tracker().track(frame)
    assert result.status == "lost" and reason in result.reason
    assert result.to_json()["reason"] == result.reason


def test_json_entry_layout():
    img, _ = drawn_mouth()
    entry = Tracker(TrackerParams(face=FACE)).track(img, 3, 0.12).to_json()
    keys = {"frame", "time", "status", "points", "outer", "inner", "bbox", "face", "head", "landmarks"}
    assert set(entry) == keys
    assert list(entry["landmarks"]) == ["eye_left", "eye_right", "nose", "mouth_left", "mouth_right"]
    assert entry["frame"] == 3 and entry["time"] == 0.12 and entry["status"] == "tracked"
    assert list(entry["points"]) == list(POINT_NAMES)
    assert len(entry["outer"]) == 30 and len(entry["inner"]) == 30
    x0, y0, x1, y1 = entry["bbox"]
    assert x0 < x1 and y0 < y1


def test_a_rolling_head_is_tracked_in_a_region_turned_level(carphone):
    """The carphone clip's first 60 frames turned progressively by up to 20 degrees about the
    frame's centre: tracked again, its points should be the unturned clip's, turned. The
    snakes move vertically only, so analysed level (turned by the head's roll) they stay
    close; left tilted (turning switched off) they drift as the roll grows. One look each
    (TrackerParams.mirrored_looks off): the rolled face's landmarks are doubted on other
    frames than the level one's, and each mirrored look is a fresh start that this rule is
    not about (a rolled corpus: TUNING.md)."""
    frames = [f.image for f in open_footage(carphone)][:60]
    h, w = frames[0].shape[:2]
    turns = [cv2.getRotationMatrix2D((w / 2, h / 2), 20.0 * i / 59, 1.0) for i in range(60)]
    turned_clip = [
        cv2.warpAffine(f, m, (w, h), borderMode=cv2.BORDER_REFLECT)
        for f, m in zip(frames, turns, strict=True)
    ]
    once = TrackerParams(mirrored_looks=False)
    tracker = Tracker(once)
    expected = []
    for i, (f, m) in enumerate(zip(frames, turns, strict=True)):
        r = tracker.track(f, i)
        assert r.tracked
        expected.append({n: m @ np.array([*r.points[n], 1.0]) for n in POINT_NAMES})

    def distances(params):
        tracker, out, r = Tracker(params), [], None
        for i, (f, want) in enumerate(zip(turned_clip, expected, strict=True)):
            r = tracker.track(f, i)
            assert r.tracked
            width = np.linalg.norm(want["corner_right"] - want["corner_left"])
            out.append(
                100
                * np.mean([np.linalg.norm(np.subtract(r.points[n], want[n])) for n in POINT_NAMES])
                / width
            )
        return np.array(out), r

    level, last_result = distances(once)
    assert abs(np.degrees(last_result.face_geometry[4]) + 20) < 6  # the head tracker measured the roll
    tilted, _ = distances(replace(once, turn_above=90.0))
    last = slice(40, 60)  # rolled 13-20 degrees
    assert np.median(level[last]) < 5.0
    assert np.median(level[last]) < 0.7 * np.median(tilted[last]), (
        np.median(level[last]),
        np.median(tilted[last]),
    )


def test_initial_outer_curves_leave_out_a_lip_maps_tail():
    """A chin's tail in the lip map drags the lower profile down over a few columns; the
    initial curve follows the lower lip instead (and a clean profile is fitted as it is)."""
    n = 16
    cols = np.arange(60)
    t = (cols - 29.5) / 29.5
    top = 40 - 8 * (1 - t**2)
    bottom = 40 + 10 * (1 - t**2)
    tail = bottom.copy()
    tail[8:14] += 12  # the tail, in 6 of the 60 columns
    left, right = (0.0, 40.0), (59.0, 40.0)
    clean = initial_outer(left, right, top, bottom, 0, n)
    tailed = initial_outer(left, right, top, tail, 0, n)
    true_lower = 40 + 10 * (1 - ((clean.xs - 29.5) / 29.5) ** 2)
    assert np.abs(clean.lower - true_lower).max() < 0.1
    assert np.abs(tailed.lower - true_lower).max() < 0.5
    np.testing.assert_allclose(tailed.upper, clean.upper)


@pytest.mark.parametrize(
    "gap_luminance, gap_hue, expected",
    [
        (150.0, 195.0, (5.0, 15.0)),  # a pale lower lip: closed, split at the lip line
        (40.0, 190.0, (11.0, 5.0)),  # the mouth cavity: darker than the lips
        (200.0, 235.0, (11.0, 5.0)),  # teeth: a hue beyond the skin's
    ],
)
def test_lip_thickness_counts_only_an_opening_as_a_gap(gap_luminance, gap_hue, expected):
    """Outer curves at rows 10 and 30; the lip map holds rows 10-20 (the upper lip and the
    dark line at row 15 where the lips meet) and 26-30, leaving rows 21-25 out."""
    h, w = 40, 60
    xs = np.linspace(0.0, w - 1.0, 16)
    outer = Contour(xs, np.full(16, 10.0), np.full(16, 30.0))
    mask = np.zeros((h, w), bool)
    mask[10:21] = mask[26:31] = True
    luminance = np.full((h, w), 120.0, np.float32)
    luminance[15] = 60.0
    hue = np.full((h, w), 170.0, np.float32)
    luminance[21:26], hue[21:26] = gap_luminance, gap_hue
    assert _lip_thickness(_middle_third(outer, mask, luminance, hue), skin_hue=200.0) == expected


def _teeth_maps(upper_row: float):
    """A smile in constructed maps: skin above row 11, a pale upper lip of the skin's hue
    (rows 11-13), teeth (14-19), the lower lip in the lip map (20-28); outer curves at
    ``upper_row`` and 28."""
    h, w = 40, 60
    outer = Contour(np.linspace(0.0, w - 1.0, 16), np.full(16, float(upper_row)), np.full(16, 28.0))
    mask = np.zeros((h, w), bool)
    mask[20:29] = True
    luminance = np.full((h, w), 150.0, np.float32)
    hue = np.full((h, w), 200.0, np.float32)
    hue[20:29], luminance[20:29] = 175.0, 120.0
    hue[14:20], luminance[14:20] = 230.0, 190.0
    hue[11:14] = 198.0
    return outer, mask, luminance, hue


def test_teeth_right_above_the_outer_upper_curve_are_measured():
    def teeth(outer, mask, luminance, hue):
        middle = _middle_third(outer, mask, luminance, hue)
        return _teeth_above(middle, skin_hue=200.0, skin_luminance=150.0, p=TrackerParams())

    assert teeth(*_teeth_maps(20.0)) == 6.0  # the curve on the teeth's lower edge
    assert teeth(*_teeth_maps(11.0)) == 0.0  # the curve above the upper lip
    outer, mask, luminance, hue = _teeth_maps(20.0)
    hue[14:20] = 203.0  # bright skin, not teeth: a hue near the skin's
    assert teeth(outer, mask, luminance, hue) == 0.0
    hue[14:20] = 220.0  # skin in a highlight beside dark lips: still nearer the skin's hue than 255
    assert teeth(outer, mask, luminance, hue) == 0.0
    outer, mask, luminance, hue = _teeth_maps(20.0)
    luminance[14:20] = 140.0  # a teeth-like hue, but darker than the skin: no teeth
    assert teeth(outer, mask, luminance, hue) == 0.0


def _drawn_outer_edges():
    """The default drawn mouth's edge potentials, 16 abscissae across it and its outer curves
    there."""
    img, truth = drawn_mouth()
    luminance, hue, _ = lux(img)
    maps = edge_potentials(*gradient_maps(hue, luminance, 1.5), SnakeParams())
    xs = np.linspace(truth["corner_left"][0], truth["corner_right"][0], 16)
    t = np.linspace(-1, 1, 16)
    return maps, xs, 190 - 14 * (1 - t**2), 190 + 16 * (1 - t**2)


def test_a_lower_lip_right_below_the_opening_is_measured():
    """An outer lower curve on the teeth's lower edge, the lower lip in the lip map below it:
    how far the lip reaches below; none where the curve is on the lower lip's own edge or has
    no opening above it."""

    def below(lower_row, hue=None):
        outer, mask, luminance, teeth_hue = _teeth_maps(11.0)
        outer = Contour(outer.xs, outer.upper, np.full(outer.xs.size, float(lower_row)))
        middle = _middle_third(outer, mask, luminance, teeth_hue if hue is None else hue)
        return _lip_below_opening(middle, mask, skin_hue=200.0, p=TrackerParams())

    assert below(19.0) == 9.0  # on the teeth's lower edge: the lip runs to row 28
    assert below(28.0) == 0.0  # on the lower lip's edge: skin below
    _, _, _, hue = _teeth_maps(11.0)
    hue[14:20] = 205.0  # skin-hued above the curve, not an opening
    assert below(19.0, hue) == 0.0


def test_the_line_between_the_lips_confirms_a_template_a_little_off_it():
    """The dark line where closed lips meet confirms the face's template when it runs across
    the template's box, even where the outline (placed by the landmarks, a few pixels off the
    lips) holds only its middle; a line that never meets the outline confirms nothing."""
    h, w = 60, 100
    xs = np.arange(w)
    t = np.clip((xs - 50) / 30.0, -1.0, 1.0)
    rows = np.arange(h)[:, None]
    inside = (np.abs(rows - 28.0) <= 3.0 * (1.0 - t**2)) & (np.abs(xs - 50) <= 30)
    box = (20, 25, 80, 31)
    skin = np.ones((h, w), bool)

    def confirmed(line_rows):
        luminance = np.full((h, w), 150.0, np.float32)
        luminance[line_rows, 20:81] = 60.0
        skin[:] = luminance > 100
        return _line_between_lips(luminance, skin, box, inside, share=0.5)

    assert confirmed(slice(27, 29))  # through the outline's middle
    assert confirmed(slice(31, 33))  # at its lower edge: only its middle column inside
    assert not confirmed(slice(45, 47))  # below it, never meeting it


def test_an_outer_curve_stuck_on_the_line_between_the_lips_moved_finds_its_lip_s_edge():
    """An outer upper curve lifted (teeth under it), or an outer lower one dropped (the lower
    lip below the opening), from the line between the lips, converges on its lip's edge; the
    other curve is left as it was, and a curve not moved stays where it was."""
    maps, xs, true_up, true_lo = _drawn_outer_edges()
    line = np.full(xs.size, 190.0)
    for move, stuck, moved_curve, kept_curve, truth, kept in (
        (lift_outer_upper, Contour(xs, line, true_lo.copy()), "upper", "lower", true_up, true_lo),
        (drop_outer_lower, Contour(xs, true_up.copy(), line), "lower", "upper", true_lo, true_up),
    ):
        not_moved = move(stuck, 0.0, maps, 190.0, SnakeParams())
        assert np.abs(getattr(not_moved, moved_curve) - truth).max() > 10.0
        moved = move(stuck, 13.0, maps, 190.0, SnakeParams())
        assert np.abs(getattr(moved, moved_curve) - truth)[1:-1].max() < 1.5, move.__name__
        np.testing.assert_array_equal(getattr(moved, kept_curve), kept)


def test_a_snake_that_is_not_a_number_is_reported_not_run():
    """A start with NaN (a diverged fit upstream) raises the chain's AnalysisError, which the
    tracker turns into a lost frame, instead of reading the force maps at an undefined row."""
    maps = np.zeros((2, 40, 60), np.float32)
    xs = np.linspace(10, 50, 16)
    upper, lower = np.full(16, 15.0), np.full(16, 25.0)
    up, lo, it = converge_pair(upper, lower, xs, maps, 20.0, SnakeParams())
    assert np.isfinite(up).all() and np.isfinite(lo).all() and it >= 1
    upper[5] = np.nan
    with pytest.raises(AnalysisError, match="diverged"):
        converge_pair(upper, lower, xs, maps, 20.0, SnakeParams())


def test_compile_loops_compiles_every_loop_the_chain_runs():
    """The warm-up before a progress bar tracks a drawn mouth through first sight and two
    tracked frames: in a fresh process with numba's JIT (the built loops need no warm-up),
    every compiled loop of the chain then has its signature (compiled or loaded), so the bar
    does not sit at its first frame compiling."""
    import os
    import subprocess
    import sys

    script = """
import importlib
from numba.core.registry import CPUDispatcher
names = ("small", "snake", "kmeans", "corners", "lipbox", "tracker")
modules = [importlib.import_module(f"liptrack.analysis.{n}") for n in names]
def kernels():
    return {f"{m.__name__}.{n}": k for m in modules for n, k in vars(m).items()
            if isinstance(k, CPUDispatcher) and k.__module__ == m.__name__}
before = [n for n, k in kernels().items() if k.signatures]
modules[-1].compile_loops()
# The helpers the kernels call are compiled into them (no signature of their own).
helpers = {f"liptrack.analysis.snake.{n}" for n in ("_force", "_cubic", "_add_row")}
helpers |= {"liptrack.analysis.small.cholesky", "liptrack.analysis.small.cholesky_solve"}
missing = [n for n, k in kernels().items() if n not in helpers and not k.signatures]
print(len(kernels()), len(before), missing)
"""
    env = {**os.environ, "LIPTRACK_LOOPS": "jit"}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    count, before, missing = out.stdout.split(" ", 2)
    assert int(count) >= 19 and int(before) == 0
    assert missing.strip() == "[]", missing


def test_a_lip_coloured_patch_below_the_mouth_is_lost_not_tracked(carphone):
    """The carphone face with its mouth painted over in the cheek's colour and a lip-coloured
    patch drawn on the chin, where no mouth can be: the frame is lost with a reason that says
    why the face's geometry refuses it, never tracked on the patch."""
    image = next(iter(open_footage(carphone))).image.copy()
    found = Tracker().track(image)
    assert found.tracked, found.reason
    prior = MouthPrior.of(detect_face(image))
    x0, y0, x1, y1 = (int(v) for v in found.bbox)
    skin = image[y0 - 2 : y0, x0 - 6 : x0].reshape(-1, 3).mean(axis=0).tolist()
    centre, axes = (int((x0 + x1) / 2), int((y0 + y1) / 2)), (int((x1 - x0) / 2) + 3, int((y1 - y0) / 2) + 3)
    cv2.ellipse(image, centre, axes, 0, 0, 360, skin, -1)
    lx, ly = found.points["outer_lower"]
    lip = image[int(ly) - 2, int(lx)].tolist()
    chin = tuple(int(v) for v in prior.to_frame(0.0, 0.75))
    cv2.ellipse(image, chin, (9, 3), 0, 0, 360, lip, -1)
    result = Tracker().track(image)
    assert result.status == "lost" and result.points is None
    # (Which check refuses it depends on what the chain makes of the patch: its place, its size.)
    assert result.reason.startswith(("mouth ", "lip region", "no lip region")), result.reason


def test_lips_of_the_skin_s_hue_are_found_by_the_line_between_them(carphone):
    """The carphone mouth recoloured to the cheek's chroma, its luminance kept (lips as red as
    a beard's skin, pale lips in warm light): the lip class finds nothing, but the dark line
    where the lips meet confirms the mouth where the face's landmarks put it, and the snakes
    find it there (the mouth painted over flat, in the test above, is lost)."""
    image = next(iter(open_footage(carphone))).image.copy()
    found = Tracker().track(image)
    assert found.tracked, found.reason
    x0, y0, x1, y1 = (int(v) for v in found.bbox)
    ycc = cv2.cvtColor(image, cv2.COLOR_BGR2YCrCb)
    cheek = ycc[y0:y1, x0 - 10 : x0 - 4].reshape(-1, 3).mean(axis=0)
    mouth = np.zeros(image.shape[:2], np.uint8)
    centre, axes = (int((x0 + x1) / 2), int((y0 + y1) / 2)), (int((x1 - x0) / 2) + 4, int((y1 - y0) / 2) + 4)
    cv2.ellipse(mouth, centre, axes, 0, 0, 360, 1, -1)
    ycc[mouth > 0, 1:] = cheek[1:]
    result = Tracker().track(cv2.cvtColor(ycc, cv2.COLOR_YCrCb2BGR))
    assert result.tracked, result.reason
    width = float(np.hypot(*np.subtract(found.points["corner_right"], found.points["corner_left"])))
    off = {n: 100.0 * np.hypot(*np.subtract(result.points[n], found.points[n])) / width for n in POINT_NAMES}
    assert np.mean(list(off.values())) < 12.0 and max(off.values()) < 20.0, off


def test_the_face_is_detected_again_every_so_many_frames(carphone):
    """The detector runs on the first frame and then every ``redetect_every`` frames (its cost
    amortised), and the landmarks follow the head in between."""
    frames = list(open_footage(carphone))[:60]
    tracker = Tracker(TrackerParams(redetect_every=25))
    detected = []
    for f in frames:
        r = tracker.track(f.image, f.index)
        assert r.tracked, (f.index, r.reason)
        assert r.landmarks is not None and r.landmarks.shape == (5, 2)
        if "detection" in r.timings:
            detected.append(f.index)
    assert detected == [0, 25, 50], detected


@pytest.mark.parametrize("cast", [(1.0, 1.0, 0.75), (1.0, 1.1, 0.7), (1.2, 1.0, 0.7)])
def test_a_colour_cast_is_balanced_on_the_face_s_own_skin(carphone, cast):
    """Under a green or blue cast (gains on B, G, R) the skin is no longer redder than its
    luminance, which Eq. 2 needs for a hue: lips and skin would be one class (the points
    land 12-18 % of the mouth's width off). The face's own cheeks then set channel gains that
    give them the usual skin chromaticity, and the mouth is found where it is without the
    cast; a face whose skin is reddish is left as it is."""
    from liptrack.analysis.face import skin_balance

    image = next(iter(open_footage(carphone))).image
    assert skin_balance(image, detect_face(image)) is None
    plain = Tracker().track(image)
    tinted = cv2.transform(image, np.diag(np.float32(cast)))
    assert skin_balance(tinted, detect_face(tinted)) is not None
    result = Tracker().track(tinted)
    assert result.tracked and result.hue_space.balance is not None
    off = [np.hypot(*np.subtract(result.points[n], plain.points[n])) for n in POINT_NAMES]
    assert 100 * np.mean(off) / plain.mouth_width < 5.0, off


def test_a_cast_clip_through_the_loop_follows_the_clip_without_the_cast(carphone):
    """The gains are the followed face's, and the loop's lip evidence and re-segmentations
    see the frame as the tracker does: every frame of a green-cast carphone clip is tracked
    through the loop, within a few per cent of the mouth's width of the clip without it."""
    from liptrack.loop.feedback import FeedbackLoop

    def run(gains):
        footage = open_footage(carphone)
        tracker, loop, out = Tracker(fps=footage.fps), FeedbackLoop(footage.width, footage.height), []
        for frame in list(footage)[:60]:
            image = cv2.transform(frame.image, np.diag(np.float32(gains)))
            out += [r for _, r in loop.push(image, tracker.track(image, frame.index, frame.time))]
        return out + [r for _, r in loop.finish()]

    plain, tinted = run((1.0, 1.0, 1.0)), run((1.0, 1.1, 0.7))
    assert all(r.tracked for r in tinted)
    off = [
        100 * np.mean([np.hypot(*np.subtract(a.points[n], b.points[n])) for n in POINT_NAMES]) / a.mouth_width
        for a, b in zip(plain, tinted, strict=True)
    ]
    assert np.median(off) < 4.0 and np.percentile(off, 90) < 8.0, (np.median(off), np.percentile(off, 90))


def test_the_tracker_s_parameters_reach_their_stages_and_travel_with_the_frame(carphone):
    """Parameters given to the tracker are the ones its stages use: a detector that searches
    too small a picture finds no face (the frame is lost, not tracked on something else); the
    LUX and the mouth geometry a frame was analysed with come back with its result, for the
    loop to see the frame as the tracker did; the paper's own hue (Eq. 2's blue weight) moves
    the points."""
    from dataclasses import replace

    from liptrack.analysis.face import DETECTOR, MOUTH_GEOMETRY
    from liptrack.analysis.lux import PAPER

    image = next(iter(open_footage(carphone))).image
    blind = Tracker(TrackerParams(detector=replace(DETECTOR, search_sides=(12,)))).track(image)
    assert not blind.tracked and "face" in blind.reason
    geometry = replace(MOUTH_GEOMETRY, centre_v=0.16)
    params = TrackerParams(lux=PAPER, prior=replace(TrackerParams().prior, geometry=geometry))
    paper = Tracker(params).track(image)
    assert paper.tracked and paper.hue_space.params is PAPER and paper.mouth_geometry is geometry
    chain = Tracker().track(image)
    assert chain.hue_space.params == TrackerParams().lux
    assert any(paper.points[n] != chain.points[n] for n in POINT_NAMES)


def test_lip_thickness_of_lips_the_lip_map_leaves_out_whole():
    """Outer curves at rows 10 and 30, no lip pixel between them (pale lips in a beard), the
    dark line where the lips meet at row 15 (LUX gives a pixel that dark hue 255): the lips
    reach from the curves to that line, not to each other's curve (no thickness: the inner
    contour would start on the outer one and show the closed mouth open)."""
    h, w = 40, 60
    xs = np.linspace(0.0, w - 1.0, 16)
    outer = Contour(xs, np.full(16, 10.0), np.full(16, 30.0))
    mask = np.zeros((h, w), bool)
    luminance = np.full((h, w), 120.0, np.float32)
    hue = np.full((h, w), 190.0, np.float32)  # the lips' pale hue, under the skin's
    luminance[15], hue[15] = 20.0, 255.0
    assert _lip_thickness(_middle_third(outer, mask, luminance, hue), skin_hue=200.0) == (5.0, 15.0)

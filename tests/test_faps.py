"""Calibration, control points to FAPs, head-motion removal and the dynamics filter."""

import numpy as np
import pytest

from liptrack.analysis.tracker import FrameResult
from liptrack.model.calibration import (
    CalibrationError,
    CalibrationParams,
    calibrate,
    head_pose,
    neutral_settled,
)
from liptrack.model.dynamics import DynamicsParams, fill_gaps, filter_channels
from liptrack.model.faps import FAP_NUMBERS, add_faps, points_to_faps

RULES = CalibrationParams()
MIN_NEUTRAL_RUN, NEUTRAL_SEARCH = RULES.min_neutral_run, RULES.neutral_search

NEUTRAL = {
    "corner_left": (150.0, 200.0),
    "corner_right": (200.0, 200.0),
    "outer_upper": (175.0, 192.0),
    "outer_lower": (175.0, 210.0),
    "inner_upper": (175.0, 200.0),
    "inner_lower": (175.0, 200.5),
}
FACE = [125, 100, 100, 100]  # x, y, w, h


def entry(i, points=None, face=FACE, status="tracked"):
    """A track file's frame."""
    if status != "tracked":
        return {"frame": i, "status": status, "reason": "test"}
    return {"frame": i, "status": "tracked", "points": dict(points or NEUTRAL), "face": list(face)}


def frame(i, points=None, face=FACE, status="tracked"):
    """A frame result, as the tracker gives it."""
    return FrameResult.from_json(entry(i, points, face, status))


def moved(**delta):
    p = dict(NEUTRAL)
    for name, (dx, dy) in delta.items():
        p[name] = (p[name][0] + dx, p[name][1] + dy)
    return p


@pytest.fixture
def cal():
    return calibrate([frame(i) for i in range(5)])


def test_calibration_from_the_closed_mouth_frames():
    frames = [frame(i) for i in range(4)] + [frame(4, moved(inner_lower=(0, 10), outer_lower=(0, 10)))]
    cal = calibrate(frames)
    assert cal.frames == (0, 3) and cal.closed
    assert cal.mw0 == pytest.approx(50.0)
    assert cal.mns0 == pytest.approx(RULES.mns_per_mw * 50.0)
    assert "estimated" in cal.mns_method
    doc = cal.to_json()
    assert doc["fapu"]["MW"] == pytest.approx(50 / 1024, abs=1e-6)
    assert calibrate(frames, (4, 4)).closed is False  # a chosen range is used as it is
    with pytest.raises(CalibrationError, match="between 10 and 20"):
        calibrate(frames, (10, 20))


OPEN = moved(inner_lower=(0, 10), outer_lower=(0, 10))


def test_one_frame_read_closed_is_no_neutral():
    """The first closed run of at least MIN_NEUTRAL_RUN frames is the neutral: a single frame
    read closed among open ones (tpsmm starts on a smile) is passed over."""
    shut = [2] + list(range(5, 5 + MIN_NEUTRAL_RUN + 1))
    frames = [frame(i, None if i in shut else OPEN) for i in range(12)]
    cal = calibrate(frames)
    assert cal.frames == (5, 5 + MIN_NEUTRAL_RUN) and cal.closed
    # Without a run that long, the longest run is taken (the first of equal ones) ...
    shut = [2, 5, 6]
    cal = calibrate([frame(i, None if i in shut else OPEN) for i in range(12)])
    assert cal.frames == (5, 6)
    # ... and with no closed frame at all, the first frames, as before.
    cal = calibrate([frame(i, OPEN) for i in range(12)])
    assert cal.frames == (0, 9) and not cal.closed


def test_the_calibration_rules_are_the_caller_s():
    """Another rule set (CalibrationParams) changes which frames are the neutral and how
    MNS0 is estimated, and the calibration records it."""
    shut = [2] + list(range(5, 5 + MIN_NEUTRAL_RUN + 1))
    frames = [frame(i, None if i in shut else OPEN) for i in range(12)]
    rules = CalibrationParams(min_neutral_run=1, mns_per_mw=0.5)
    cal = calibrate(frames, params=rules)
    assert cal.frames == (2, 2) and cal.params is rules
    assert cal.mns0 == pytest.approx(25.0) and "0.50 x MW0" in cal.mns_method
    assert calibrate(frames).frames == (5, 5 + MIN_NEUTRAL_RUN)


def test_the_neutral_is_looked_for_at_the_start():
    late = [frame(i, OPEN) for i in range(NEUTRAL_SEARCH)] + [frame(NEUTRAL_SEARCH + i) for i in range(5)]
    assert calibrate(late).frames == (0, 9)  # a rest two seconds in is no start


def test_the_loop_waits_until_the_neutral_is_settled():
    """The feedback loop holds frames back until waiting longer cannot change the neutral."""
    seen = [frame(0, OPEN), frame(1), frame(2, OPEN)]
    assert not neutral_settled(seen)  # one closed frame: a longer run may come
    seen += [frame(i) for i in range(3, 3 + MIN_NEUTRAL_RUN)]
    assert not neutral_settled(seen)  # the run may go on
    seen.append(frame(3 + MIN_NEUTRAL_RUN, OPEN))
    assert neutral_settled(seen)  # ended by an open mouth
    assert neutral_settled([frame(i) for i in range(10)])  # as many as are averaged
    assert neutral_settled([frame(i, OPEN) for i in range(NEUTRAL_SEARCH)])  # none at the start


def test_neutral_gives_zero(cal):
    faps = points_to_faps(NEUTRAL, cal)
    assert all(abs(v) < 1e-9 for v in faps.values())


def test_mouth_opening_signs(cal):
    # Lower lip 10 px down, upper lip 2 px up: open_jaw > 0, 5 and 52 < 0, 4 and 51 < 0.
    p = moved(outer_lower=(0, 10), inner_lower=(0, 10), outer_upper=(0, -2), inner_upper=(0, -2))
    faps = points_to_faps(p, cal)
    mns = cal.mns0 / 1024
    assert faps[3] == pytest.approx(10 / mns) and faps[52] == pytest.approx(-10 / mns)
    assert faps[5] == pytest.approx(-10 / mns)
    assert faps[4] == pytest.approx(-2 / mns) and faps[51] == pytest.approx(-2 / mns)
    closing = points_to_faps(moved(outer_lower=(0, -3)), cal)
    assert closing[3] == pytest.approx(0.0, abs=1e-9) and closing[52] > 0  # open_jaw never goes below 0


def test_smile_and_stretch_use_the_face_own_left_and_right(cal):
    # The image's right corner is the face's left in ordinary footage.
    p = moved(corner_right=(5, -4), corner_left=(0, 0))
    faps = points_to_faps(p, cal)
    mw, mns = cal.mw0 / 1024, cal.mns0 / 1024
    assert faps[53] == pytest.approx(5 / mw) and faps[6] == pytest.approx(5 / mw)
    assert faps[59] == pytest.approx(4 / mns) and faps[12] == pytest.approx(4 / mns)
    assert faps[54] == 0 and faps[60] == 0
    # Mirrored (selfie) footage: the same motion belongs to the face's right corner.
    mirrored = points_to_faps(p, cal, mirrored=True)
    assert mirrored[54] == pytest.approx(5 / mw) and mirrored[60] == pytest.approx(4 / mns)
    assert mirrored[53] == 0 and mirrored[59] == 0
    # Both corners outward: both stretch FAPs positive.
    wide = points_to_faps(moved(corner_left=(-3, 0), corner_right=(3, 0)), cal)
    assert wide[53] > 0 and wide[54] > 0 and wide[6] > 0 and wide[7] > 0


def test_head_motion_is_removed(cal):
    """Translate, scale and roll the whole head: the FAPs stay at zero."""
    angle, scale, shift = 0.12, 1.3, np.array([20.0, -15.0])
    fx, fy, fw, fh = FACE
    centre = np.array([fx + fw / 2, fy + fh / 2])
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])

    def move(p):
        return tuple(scale * rot @ (np.asarray(p) - centre) + centre + shift)

    points = {n: move(p) for n, p in moved(outer_lower=(0, 6)).items()}
    w = fw * scale
    face = [centre[0] + shift[0] - w / 2, centre[1] + shift[1] - w / 2, w, w]
    f = frame(0, points, face)
    faps = points_to_faps(points, cal, head_pose(f, cal))
    assert faps[52] == pytest.approx(-6 / (cal.mns0 / 1024), rel=1e-6)
    others = [v for k, v in faps.items() if k not in (3, 52)]
    assert max(abs(v) for v in others) < 1e-6


def test_filter_step_is_smooth_and_settles():
    fps = 25.0
    x = np.zeros((50, 1))
    x[10:] = 100.0
    y = filter_channels(x, fps)[:, 0]
    assert (y[:10] == 0).all()  # a neutral start stays neutral
    assert y.max() < 102.0  # damping 0.8: 1.5 % of overshoot
    assert abs(y[-1] - 100.0) < 0.5
    assert 20 < y[10] < 60 and y[12] > 95  # it follows within a couple of frames, not instantly
    raw = filter_channels(x, fps, DynamicsParams(time_constant=0.0))
    np.testing.assert_array_equal(raw[:, 0], x[:, 0])


def test_single_frame_outliers_are_rejected():
    x = np.zeros((30, 2))
    x[12, 0] = 500.0  # one mistracked frame
    x[12:16, 1] = 300.0  # a real closure of four frames
    y = filter_channels(x, 25.0)
    assert np.abs(y[:, 0]).max() < 1.0
    assert y[:, 1].max() > 200.0


def test_add_faps_to_a_track():
    frames = [entry(i) for i in range(5)]
    frames += [entry(5 + i, moved(outer_lower=(0, 12), inner_lower=(0, 12))) for i in range(10)]
    frames.insert(8, entry(8, status="lost"))
    for i, f in enumerate(frames):
        f["frame"] = i
    doc = {"format": "liptrack.track/1", "fps": 25.0, "frames": frames}
    add_faps(doc)
    assert doc["calibration"]["frames"] == [0, 4] and doc["faps_supported"] == list(FAP_NUMBERS)
    assert all("faps" in f for f in frames)
    assert "faps_raw" not in frames[8] and "faps_raw" in frames[9]
    assert all(abs(v) <= 1 for v in frames[2]["faps"].values())
    assert frames[-1]["faps"]["52"] < -600 and frames[-1]["faps"]["3"] > 600
    assert all(isinstance(v, int) for v in frames[-1]["faps"].values())


def test_the_faps_start_from_the_feedback_loops_neutral():
    """When the loop ran, the FAPs' neutral is the one its model was calibrated on (the live
    link's too), not one found again on the points it corrected; a given range still wins."""
    frames = [entry(i) for i in range(4)] + [entry(4 + i, OPEN) for i in range(4)]
    frames += [entry(8 + i) for i in range(4)]
    doc = {"format": "liptrack.track/1", "fps": 25.0, "frames": frames}
    add_faps(doc)
    assert doc["calibration"]["frames"] == [0, 3]
    doc = {
        "format": "liptrack.track/1",
        "fps": 25.0,
        "frames": frames,
        "feedback": {"calibration_frames": [8, 11]},
    }
    add_faps(doc)
    assert doc["calibration"]["frames"] == [8, 11]
    add_faps(doc, frame_range=(4, 7))
    assert doc["calibration"]["frames"] == [4, 7]


def test_the_faps_of_occluded_points_are_bridged_not_measured():
    """Points the loop held as occluded were not seen: their FAPs are left out of the raw
    values and filled from the frames around (the others are measured as usual)."""
    frames = [entry(i) for i in range(5)]
    frames += [entry(5 + i, moved(outer_lower=(0, 2 * i), inner_lower=(0, 2 * i))) for i in range(10)]
    for f in frames[8:11]:
        f["occluded"] = ["outer_lower", "inner_lower"]
        f["points"] = dict(frames[7]["points"])  # held where frame 7 had them
    doc = {"format": "liptrack.track/1", "fps": 25.0, "frames": frames}
    add_faps(doc, dynamics=DynamicsParams(time_constant=0.0))
    assert "52" not in frames[9]["faps_raw"] and "4" in frames[9]["faps_raw"]
    assert "52" in frames[7]["faps_raw"] and "52" in frames[11]["faps_raw"]
    # Bridged between frames 7 and 11, not held at frame 7's value.
    opening = [frames[i]["faps"]["52"] for i in range(7, 12)]
    assert all(a > b for a, b in zip(opening, opening[1:], strict=False)), opening


def test_fill_gaps_per_channel():
    values = np.array([[0.0, 0.0], [np.nan, 1.0], [2.0, np.nan], [3.0, 3.0]])
    known = np.isfinite(values)
    np.testing.assert_allclose(fill_gaps(values, known), [[0, 0], [1, 1], [2, 2], [3, 3]])
    np.testing.assert_allclose(
        fill_gaps(values, np.array([True, False, False, True])), [[0, 0], [1, 1], [2, 2], [3, 3]]
    )


def _smoothed(results):
    from liptrack.model.dynamics import PointSmoother

    smoother, out = PointSmoother(), []
    for r in results:
        out += smoother.push(r.frame, r)
    return out + smoother.finish()


def test_the_points_lose_a_one_frame_misread_and_keep_a_steady_motion():
    # The lower lip opening 1 pixel a frame, one frame misread 12 pixels low.
    frames = [frame(i, moved(outer_lower=(0.0, float(i)))) for i in range(10)]
    frames[5].points = moved(outer_lower=(0.0, 5.0 + 12.0))
    done = _smoothed(frames)
    assert [item for item, _ in done] == list(range(10))  # every frame, in order
    lower = [r.points["outer_lower"][1] - NEUTRAL["outer_lower"][1] for _, r in done]
    # Of the 12 pixels, less than a frame's motion is left (the median of three takes the
    # next frame's value beside a misread); the steady frames are untouched.
    assert np.allclose(lower, range(10), atol=0.8), lower
    assert lower[:3] == [0.0, 1.0, 2.0] and lower[8:] == [8.0, 9.0]
    assert all(r.points["corner_left"] == NEUTRAL["corner_left"] for _, r in done)


def test_a_lost_frame_ends_the_points_run():
    frames = [frame(i, moved(outer_lower=(0.0, 10.0 * (i % 2)))) for i in range(7)]
    frames[3] = frame(3, status="lost")
    done = dict(_smoothed(frames))
    assert done[3].points is None and done[3].status == "lost"
    # Frames 2 and 4 end their runs: kept as tracked, never mixed with the lost frame's.
    assert done[2].points["outer_lower"] == frames[2].points["outer_lower"]
    assert done[4].points["outer_lower"] == frames[4].points["outer_lower"]
    # Inside a run, a point that flips every frame is brought to its middle.
    assert done[1].points["outer_lower"][1] == pytest.approx(NEUTRAL["outer_lower"][1])


def test_the_points_are_held_two_frames_and_the_rest_comes_at_the_end():
    from liptrack.model.dynamics import PointSmoother

    smoother = PointSmoother()
    assert smoother.push("a", frame(0)) == [] and smoother.push("b", frame(1)) == []
    assert [item for item, _ in smoother.push("c", frame(2))] == ["a"]
    assert [item for item, _ in smoother.finish()] == ["b", "c"]

"""The mouth's mirror axis (symmetry.mirror_axis): on a real mouth made symmetric about a
known column, turned, and on the dev clips' real mouths with a corner found too far out."""

import json

import cv2
import numpy as np
import pytest

from liptrack.analysis.lux import lux_luminance
from liptrack.analysis.symmetry import mirror_axis
from liptrack.analysis.tracker import PriorParams, Tracker
from liptrack.io.footage import open_footage


@pytest.fixture(scope="module")
def carphone_mouth(carphone):
    """The carphone clip's first frame (its luminance) and the chain's corners on it."""
    frame = next(iter(open_footage(carphone))).image
    result = Tracker().track(frame)
    assert result.tracked
    return (
        lux_luminance(frame),
        np.array(result.points["corner_left"]),
        np.array(result.points["corner_right"]),
    )


def symmetric_about(luminance: np.ndarray, column: int) -> np.ndarray:
    """``luminance`` with its columns right of ``column`` replaced by those left of it, mirrored."""
    out = luminance.copy()
    reach = min(column, out.shape[1] - 1 - column)
    out[:, column + 1 : column + 1 + reach] = out[:, column - reach : column][:, ::-1]
    return out


def test_a_mouth_mirrored_about_a_column_has_its_axis_there_whatever_its_corners(carphone_mouth):
    luminance, left, right = carphone_mouth
    width = float(right[0] - left[0])
    axis_x = round(0.5 * (left[0] + right[0]))
    picture = symmetric_about(luminance, axis_x)
    # Corners placed unevenly about the axis (one found too far out): the axis stays.
    for out_left, out_right in ((0.5, 0.5), (0.6, 0.45), (0.42, 0.58)):
        lx, rx = axis_x - out_left * width, axis_x + out_right * width
        y = 0.5 * (left[1] + right[1])
        offset, score = mirror_axis(picture, (lx, y), (rx, y))
        found = 0.5 * (lx + rx) + offset * (rx - lx)
        assert abs(found - axis_x) <= 0.01 * width, (out_left, out_right, found, axis_x)
        assert score > 0.99


def test_the_axis_is_found_along_a_turned_mouth(carphone_mouth):
    luminance, left, right = carphone_mouth
    width = float(right[0] - left[0])
    axis_x = round(0.5 * (left[0] + right[0]))
    y = 0.5 * (left[1] + right[1])
    picture = symmetric_about(luminance, axis_x)
    # Turned by 15 degrees about the mouth's middle; the corners with it, the left one 0.1 further out.
    turn = cv2.getRotationMatrix2D((float(axis_x), float(y)), 15.0, 1.0)
    turned = cv2.warpAffine(picture, turn, picture.shape[::-1], flags=cv2.INTER_LINEAR)
    corners = np.array([[axis_x - 0.6 * width, y, 1.0], [axis_x + 0.5 * width, y, 1.0]]) @ turn.T
    offset, score = mirror_axis(turned, corners[0], corners[1])
    found = corners[0] + (0.5 + offset) * (corners[1] - corners[0])
    assert np.hypot(*(found - (axis_x, y))) <= 0.015 * width
    assert score > 0.95


def test_noise_mirrors_no_axis_well():
    rng = np.random.default_rng(0)
    noise = rng.uniform(0, 255, (120, 160)).astype(np.float32)
    _, score = mirror_axis(noise, (50.0, 60.0), (110.0, 60.0))
    assert score < 0.3


def test_corners_too_close_have_no_axis():
    assert mirror_axis(np.zeros((40, 40), np.float32), (20.0, 20.0), (23.0, 20.0)) is None


def test_on_real_mouths_a_corner_found_too_far_out_moves_the_midpoint_not_the_axis(dev_data):
    """The GRID speaker's frames, the reference landmarker's corners with the left one moved
    out by a tenth of the mouth's width: the corners' midpoint is then 5 % of the width or
    more off the reference's middle, and the mirror axis nearer it in nearly every frame."""
    clip = dev_data / "grid_bbaf2n.mpg"
    reference = json.loads((dev_data / "reference" / "grid_bbaf2n.dlib68.json").read_text())
    points = {f["frame"]: f["points"] for f in reference["frames"] if f.get("points")}
    off_midpoint, off_axis = [], []
    for frame in open_footage(clip):
        if frame.index % 3 or frame.index not in points:
            continue
        p = {k: np.array(v, float) for k, v in points[frame.index].items()}
        left, right = p["corner_left"], p["corner_right"]
        width = float(np.hypot(*(right - left)))
        along = (right - left) / width
        middle = np.mean([p[n] for n in ("outer_upper", "outer_lower", "inner_upper", "inner_lower")], axis=0)
        moved = left - 0.1 * width * along
        offset, _ = mirror_axis(lux_luminance(frame.image), moved, right)
        axis = moved + (0.5 + offset) * (right - moved)
        off_midpoint.append(abs((0.5 * (moved + right) - middle) @ along) / width)
        off_axis.append(abs((axis - middle) @ along) / width)
    off_midpoint, off_axis = np.array(off_midpoint), np.array(off_axis)
    assert len(off_axis) >= 20
    # Measured: the midpoint 6.1 % off (median), the axis 2.4 %, nearer in every frame.
    assert np.median(off_midpoint) > 0.05
    assert np.median(off_axis) < 0.5 * np.median(off_midpoint)
    assert np.mean(off_axis < off_midpoint) >= 0.9, np.round(off_axis - off_midpoint, 3)


def test_the_tracker_s_middle_follows_the_mirror_axis_frame_by_frame(carphone):
    """A frame's middle_shift (where its middle points lie from the corners' midpoint, and what
    the loop re-centres them with after moving a corner) follows the mouth's mirror axis frame
    by frame, not only the nose at each detection, and stays within the nose's reach and the
    axis' pull. (The carphone frames enlarged twice: its mouth, 16 pixels wide, is too small
    for the axis.)"""
    params = PriorParams()
    tracker = Tracker()
    shifts = []
    for frame in open_footage(carphone):
        if frame.index >= 30:
            break
        image = cv2.resize(frame.image, None, fx=2, fy=2, interpolation=cv2.INTER_CUBIC)
        result = tracker.track(image, frame.index)
        if result.tracked:
            shifts.append(round(result.middle_shift, 4))
    assert len(shifts) >= 25
    assert len(set(shifts)) > 5  # the nose's shift alone changes at a detection, every 25 frames
    reach = params.max_middle_shift + params.mirror_weight * params.mirror_max_disagreement
    assert max(abs(s) for s in shifts) <= reach


def test_a_mouth_too_small_to_mirror_keeps_the_nose_s_middle(carphone):
    """The carphone speaker's mouth, 16 pixels wide as filmed: its middle shifts only with
    the nose, at the detections (frame 0's looks at the frame as it is and mirrored, each with
    its own detection, averaged; then the followed face's)."""
    tracker = Tracker()
    shifts = set()
    for frame in open_footage(carphone):
        if frame.index >= 20:
            break
        result = tracker.track(frame.image, frame.index)
        assert result.tracked and result.mouth_width < 24
        shifts.add(round(result.middle_shift, 6))
    assert len(shifts) <= 2, shifts

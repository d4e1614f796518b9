"""Pictures for people: the overlay drawn at its place, in the frame and in a close-up."""

import numpy as np
from conftest import drawn_mouth, face_box_for

from liptrack.analysis.tracker import Tracker, TrackerParams
from liptrack.viz.overlay import OUTER_COLOUR, draw_result, mouth_closeup, stage_images

#: The face of the default drawn mouth (no detector finds one on plain skin).
FACE = face_box_for(drawn_mouth()[1])


def _red(pixel) -> bool:
    b, g, r = (int(v) for v in pixel)
    return r > 180 and g < 90 and b < 90


def _white(pixel) -> bool:
    return min(int(v) for v in pixel) > 220


def _around(picture, u, v):
    return picture[round(v) - 1 : round(v) + 2, round(u) - 1 : round(u) + 2].reshape(-1, 3)


def test_the_close_up_draws_each_point_where_the_frame_has_it():
    img, truth = drawn_mouth()
    result = Tracker(TrackerParams(face=FACE)).track(img)
    assert result.tracked, result.reason
    whole = draw_result(img, result)
    for x, y in result.points.values():
        assert _red(whole[round(y), round(x)])
    # The close-up: four by three around the lip box, its width and as much again.
    up = mouth_closeup(img, result, height=240)
    assert up.shape == (240, 320, 3)
    x0, y0, x1, y1 = result.bbox
    half = x1 - x0
    scale = 240 / (1.5 * half)
    ox, oy = 0.5 * (x0 + x1) - half, 0.5 * (y0 + y1) - 0.75 * half

    def mapped(x, y):
        return (x + 0.5 - ox) * scale - 0.5, (y + 0.5 - oy) * scale - 0.5

    for name, (x, y) in result.points.items():
        assert any(_red(p) for p in _around(up, *mapped(x, y))), name
    # The truth's points as white crosses at their places.
    crossed = mouth_closeup(img, result, truth, height=240)
    for name, (x, y) in truth.items():
        assert any(_white(p) for p in _around(crossed, *mapped(x, y))), name


def test_a_lost_frame_closes_up_on_the_truth_or_shows_the_whole_frame():
    img, truth = drawn_mouth()
    lost = Tracker(TrackerParams(face=FACE)).track(np.full_like(img, 128))
    assert not lost.tracked
    assert mouth_closeup(img, lost, truth, height=120).shape[0] == 120
    assert mouth_closeup(img, lost).shape == img.shape


def test_the_stage_pictures_are_enlarged_with_the_marks_at_their_places():
    img, _ = drawn_mouth()
    tracker = Tracker(TrackerParams(face=FACE))
    tracker.debug = True
    stages = tracker.track(img).stages
    image = stages.image.copy()
    small, big = stage_images(stages), stage_images(stages, scale=4)
    np.testing.assert_array_equal(stages.image, image)  # drawn on copies, at either size
    np.testing.assert_array_equal(small["image"], image)
    assert small.keys() == big.keys() >= {"image", "hue_U", "classes", "lip_box", "snakes"}
    for name, pic in small.items():
        assert big[name].shape == (4 * pic.shape[0], 4 * pic.shape[1], 3), name
    # Each pixel a block: the enlarged map holds the working map's values.
    np.testing.assert_array_equal(big["classes"][1::4, 1::4], small["classes"])
    # The outer contour drawn where its points are, at the enlarged size.
    outer = np.array(OUTER_COLOUR)
    for x, y in stages.outer.polygon()[1:-1:3]:
        u, v = (x + 0.5) * 4 - 0.5, (y + 0.5) * 4 - 0.5
        near = big["snakes"][round(v) - 1 : round(v) + 2, round(u) - 1 : round(u) + 2].reshape(-1, 3)
        assert np.abs(near.astype(int) - outer).sum(axis=1).min() < 120, (x, y)

"""Face framing on real footage: the coarse detection pass, the fine one for small faces,
and the re-check near a known face."""

import numpy as np

from liptrack.face import DETECTION_PASSES, _detect_in, detect_face, overlap
from liptrack.footage import open_footage


def first_frame(path):
    return next(iter(open_footage(path))).image


def test_the_carphone_face_is_found_where_it_is(carphone):
    image = first_frame(carphone)
    x, y, w, h = detect_face(image)
    # The speaker's face fills the middle of the 176x144 frame.
    assert 50 <= w <= 110 and w == h
    assert 20 <= x + w / 2 <= 120 and 30 <= y + h / 2 <= 110


def test_a_small_face_in_a_wide_frame_is_found_by_the_finer_pass(carphone):
    """The same face pasted into a frame over twice as large: about a fifth of the frame's
    height, below the coarse pass's smallest face, so only the 320-pixel pass finds it, at the
    same place."""
    image = first_frame(carphone)
    big = detect_face(image)
    canvas = np.full((300, 400, 3), 90, np.uint8)
    canvas[100:244, 150:326] = image
    (width, smallest), _ = DETECTION_PASSES
    scale = width / 400
    assert not _detect_in(canvas, 0, 0, scale, max(24, int(smallest * scale * 300)))
    found = detect_face(canvas)
    assert found is not None
    moved = (big[0] + 150, big[1] + 100, big[2], big[3])
    assert overlap(found, moved) > 0.6, (found, moved)


def test_a_recheck_keeps_the_known_face_when_nothing_is_there(carphone):
    image = first_frame(carphone)
    face = detect_face(image)
    blank = np.full_like(image, 120)
    assert detect_face(blank, face) == face
    again = detect_face(image, face)
    assert overlap(again, face) > 0.7

"""Face framing on real footage: the coarse detection pass, the fine one for small faces,
the re-check near a known face, and the head tracker between detections."""

import cv2
import numpy as np
import pytest

from liptrack.face import DETECTION_PASSES, _detect_in, detect_face, overlap
from liptrack.footage import open_footage
from liptrack.motion import HeadTracker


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


def _head_step(carphone, radians: float = 0.0, zoom: float = 1.0, enlarge: int = 1):
    """The head tracker seeded on the first frame (enlarged ``enlarge`` times, as HD footage
    of the same face), then fed that frame turned by ``radians`` and zoomed by ``zoom`` about
    the face: (the tracker, the similarity it measured or None)."""
    image = first_frame(carphone)
    if enlarge > 1:
        image = cv2.resize(image, None, fx=enlarge, fy=enlarge, interpolation=cv2.INTER_CUBIC)
    face = detect_face(image)
    centre = (face[0] + face[2] / 2, face[1] + face[3] / 2)
    matrix = cv2.getRotationMatrix2D(centre, np.degrees(radians), zoom)
    head = HeadTracker()
    assert head.seed(image, face)
    return head, head.update(cv2.warpAffine(image, matrix, image.shape[1::-1], borderMode=cv2.BORDER_REFLECT))


@pytest.mark.parametrize("enlarge", [1, 6])
def test_the_head_tracker_follows_a_small_zoom_but_not_a_jump(carphone, enlarge):
    """Real footage zoomed about the face: 1.5 % from one frame to the next is head motion and
    is measured; 8 % is no head (a lamp switched on, a cut: the features fail) and the
    tracker gives no motion, to be seeded again, rather than a wrong head pose. The same on
    the frame enlarged six times (1056 x 864, a face of 370 pixels), where the tracker works on
    halved grey windows."""
    head, matrix = _head_step(carphone, zoom=1.015, enlarge=enlarge)
    assert matrix is not None
    assert head.grey.halvings == (0 if enlarge == 1 else 1)
    assert abs(float(np.hypot(matrix[0, 0], matrix[1, 0])) - 1.015) < 0.005
    head, matrix = _head_step(carphone, zoom=1.08, enlarge=enlarge)
    assert matrix is None and head.points is None


@pytest.mark.parametrize("enlarge", [1, 6])
def test_the_head_tracker_follows_a_jolt_but_not_a_spin(carphone, enlarge):
    """A head rolls up to 0.076 rad (4.4 degrees) in one frame in the tpsmm clip's jolts: such
    a roll is measured (Lucas-Kanade's windows see a little less of it than there is: 0.075
    here); 0.25 rad is no head. The same on the frame enlarged six times."""
    _, matrix = _head_step(carphone, radians=0.09, enlarge=enlarge)
    assert matrix is not None
    # Beyond the former limit (0.06), within the present one; OpenCV's angle turns the other
    # way round from the image's y down.
    assert 0.06 < -float(np.arctan2(matrix[1, 0], matrix[0, 0])) < HeadTracker.MAX_ROLL_STEP
    head, matrix = _head_step(carphone, radians=0.25, enlarge=enlarge)
    assert matrix is None and head.points is None


def test_the_head_tracker_measures_a_shift_on_hd_footage_in_frame_pixels(carphone):
    """On the frame enlarged six times (halved grey windows) a shift of 7.5 frame pixels is
    measured as 7.5 frame pixels, not in the halved window's pixels."""
    image = cv2.resize(first_frame(carphone), None, fx=6, fy=6, interpolation=cv2.INTER_CUBIC)
    face = detect_face(image)
    head = HeadTracker()
    assert head.seed(image, face)
    moved = cv2.warpAffine(image, np.float32([[1, 0, 7.5], [0, 1, -3.0]]), image.shape[1::-1])
    matrix = head.update(moved)
    assert matrix is not None
    np.testing.assert_allclose(matrix[:, 2], [7.5, -3.0], atol=0.3)
    np.testing.assert_allclose(matrix[:, :2], np.eye(2), atol=0.005)


def test_the_tracker_renews_head_features_before_they_run_out(carphone):
    """RANSAC drops features on every frame; new ones are picked on the frame where fewer
    than MIN_FEATURES are left, its motion measured, so no frame's head motion is lost
    waiting for the features to fail (tpsmm lost five frames so, and its head pose drifted)."""
    from liptrack.tracker import Tracker

    frames = list(open_footage(carphone))[:3]
    tracker = Tracker()
    tracker.track(frames[0].image)
    tracker.track(frames[1].image)
    head = tracker._head
    assert len(head.points) >= HeadTracker.MIN_FEATURES
    head.points = head.points[: HeadTracker.MIN_FEATURES - 1]  # as if RANSAC had dropped the rest
    geometry = tracker._face_geom
    tracker.track(frames[2].image)
    assert tracker._face_geom != geometry  # this frame's motion was measured ...
    assert len(head.points) > HeadTracker.MIN_FEATURES  # ... and the features renewed on it

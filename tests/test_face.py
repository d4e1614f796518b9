"""Face framing on real footage: YuNet's face and landmarks, the search for a small face, the
re-check near a known face, several faces, the mouth prior, and the head tracker between
detections."""

import json
import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from liptrack.analysis.face import (
    DETECTOR,
    LANDMARKS,
    Face,
    FaceDetector,
    MouthPrior,
    detect_face,
    overlap,
)
from liptrack.analysis.motion import MOTION, HeadTracker
from liptrack.analysis.tracker import Tracker, TrackerParams
from liptrack.bench.views import turned
from liptrack.io.footage import open_footage


def first_frame(path):
    return next(iter(open_footage(path))).image


def test_the_carphone_face_and_its_landmarks_are_found_where_they_are(carphone):
    image = first_frame(carphone)
    face = detect_face(image)
    x, y, w, h = face.box
    # The speaker's face fills the middle of the 176x144 frame.
    assert 35 <= w <= 80 and 1.0 <= h / w <= 1.6 and face.score > 0.8
    assert 20 <= x + w / 2 <= 120 and 30 <= y + h / 2 <= 110
    p = {name: face.landmark(name) for name in LANDMARKS}
    # Image left and right, top to bottom: eyes, nose, mouth; all inside the box.
    assert p["eye_left"][0] < p["eye_right"][0] and p["mouth_left"][0] < p["mouth_right"][0]
    assert (
        max(p["eye_left"][1], p["eye_right"][1]) < p["nose"][1] < min(p["mouth_left"][1], p["mouth_right"][1])
    )
    assert ((face.landmarks >= [x, y]) & (face.landmarks <= [x + w, y + h])).all()
    assert abs(face.roll) < 0.2


def test_a_small_face_in_a_wide_frame_is_found_by_the_larger_search(carphone):
    """The carphone face pasted into a 1920x1080 frame: at the first search size it is a few
    pixels wide and not found; the larger search finds it where it was pasted."""
    image = first_frame(carphone)
    near = detect_face(image)
    canvas = np.full((1080, 1920, 3), 90, np.uint8)
    canvas[600:744, 1200:1376] = image
    assert FaceDetector.detect(canvas, DETECTOR.search_sides[0] / 1920) == []
    found = detect_face(canvas)
    assert found is not None
    moved = (near.box[0] + 1200, near.box[1] + 600, near.box[2], near.box[3])
    assert overlap(found.box, moved) > 0.6, (found.box, moved)
    np.testing.assert_allclose(found.landmarks, near.landmarks + [1200, 600], atol=3.0)


def _two_faces(carphone):
    """The carphone face twice: small on the left, 1.6 times as large on the right."""
    image = first_frame(carphone)
    canvas = np.full((300, 600, 3), 90, np.uint8)
    canvas[20:164, 20:196] = image
    big = cv2.resize(image, None, fx=1.6, fy=1.6, interpolation=cv2.INTER_CUBIC)
    canvas[40 : 40 + big.shape[0], 300 : 300 + big.shape[1]] = big
    return canvas


def test_of_several_faces_the_largest_is_taken_and_a_followed_one_is_kept(carphone):
    canvas = _two_faces(carphone)
    largest = detect_face(canvas)
    assert largest.box[0] > 300  # the larger face, on the right
    small = next(f for f in FaceDetector.detect(canvas) if f.box[0] < 300)
    # A re-check near the small face finds the small face, not the larger one beside it.
    again = detect_face(canvas, small)
    assert again is not None and overlap(again.box, small.box) > 0.6
    # Nothing near: None, not the other face (a speaker is never swapped for another).
    blank = canvas.copy()
    blank[:, :300] = 90
    assert detect_face(blank, small) is None


def test_a_face_box_given_by_the_user_picks_the_face_in_it(carphone):
    """--face around the smaller of two faces: the tracker follows that one, not the largest."""
    canvas = _two_faces(carphone)
    small = next(f for f in FaceDetector.detect(canvas) if f.box[0] < 300)
    box = tuple(round(v) for v in small.box)
    result = Tracker(TrackerParams(face=box)).track(canvas)
    assert result.tracked, result.reason
    assert all(x < 300 for x, _ in result.points.values())
    assert Tracker().track(canvas).points["corner_left"][0] > 300  # the largest, by default


def test_a_face_moves_with_a_similarity():
    face = Face.from_box((100, 50, 80, 104))
    turn = cv2.getRotationMatrix2D((140.0, 102.0), 10.0, 1.1)
    moved = face.moved(turn)
    expected = face.landmarks @ turn[:, :2].T + turn[:, 2]
    np.testing.assert_allclose(moved.landmarks, expected)
    assert moved.box[2] == pytest.approx(88.0) and moved.box[3] == pytest.approx(114.4)
    # OpenCV's positive angle turns counter-clockwise on the screen: the eyes' line rises to the right.
    assert moved.roll == pytest.approx(face.roll - np.radians(10.0), abs=1e-6)


def test_the_mouth_prior_agrees_with_the_tracked_mouth_and_not_with_a_nose(carphone):
    image = first_frame(carphone)
    result = Tracker().track(image)
    assert result.tracked, result.reason
    prior = MouthPrior.of(detect_face(image))
    u, v = prior.to_mouth(*prior.to_frame(0.3, -0.2))
    assert u == pytest.approx(0.3) and v == pytest.approx(-0.2)
    assert prior.disagreement(result.points) is None
    # The same points moved up to the nose, or stretched twice as wide: not this face's mouth.
    up = prior.nose - prior.origin
    raised = {n: (x + up[0], y + up[1]) for n, (x, y) in result.points.items()}
    assert "nose" in prior.disagreement(raised)
    cx = 0.5 * (result.points["corner_left"][0] + result.points["corner_right"][0])
    wide = {n: (cx + 2.2 * (x - cx), y) for n, (x, y) in result.points.items()}
    assert "wide" in prior.disagreement(wide)


def _head_step(carphone, radians: float = 0.0, zoom: float = 1.0, enlarge: int = 1):
    """The head tracker seeded on the first frame (enlarged ``enlarge`` times, as HD footage
    of the same face), then fed that frame turned by ``radians`` and zoomed by ``zoom`` about
    the face: (the tracker, the similarity it measured or None)."""
    image = first_frame(carphone)
    if enlarge > 1:
        image = cv2.resize(image, None, fx=enlarge, fy=enlarge, interpolation=cv2.INTER_CUBIC)
    face = detect_face(image).int_box
    centre = (face[0] + face[2] / 2, face[1] + face[3] / 2)
    matrix = cv2.getRotationMatrix2D(centre, np.degrees(radians), zoom)
    head = HeadTracker()
    assert head.seed(image, face)
    return head, head.update(cv2.warpAffine(image, matrix, image.shape[1::-1], borderMode=cv2.BORDER_REFLECT))


@pytest.mark.parametrize("enlarge", [1, 7])
def test_the_head_tracker_follows_a_small_zoom_but_not_a_jump(carphone, enlarge):
    """Real footage zoomed about the face: 1.5 % from one frame to the next is head motion and
    is measured; 8 % is no head (a lamp switched on, a cut: the features fail) and the
    tracker gives no motion, to be seeded again, rather than a wrong head pose. The same on
    the frame enlarged seven times (1232 x 1008, a face of 340 pixels), where the tracker works on
    halved grey windows."""
    head, matrix = _head_step(carphone, zoom=1.015, enlarge=enlarge)
    assert matrix is not None
    assert head.grey.halvings == (0 if enlarge == 1 else 1)
    assert abs(float(np.hypot(matrix[0, 0], matrix[1, 0])) - 1.015) < 0.005
    head, matrix = _head_step(carphone, zoom=1.08, enlarge=enlarge)
    assert matrix is None and head.points is None


@pytest.mark.parametrize("enlarge", [1, 7])
def test_the_head_tracker_follows_a_jolt_but_not_a_spin(carphone, enlarge):
    """A head rolls up to 0.076 rad (4.4 degrees) in one frame in the tpsmm clip's jolts: such
    a roll is measured (Lucas-Kanade's windows see a little less of it than there is: 0.075
    here); 0.25 rad is no head. The same on the frame enlarged seven times."""
    _, matrix = _head_step(carphone, radians=0.09, enlarge=enlarge)
    assert matrix is not None
    # Beyond the former limit (0.06), within the present one; OpenCV's angle turns the other
    # way round from the image's y down.
    assert 0.06 < -float(np.arctan2(matrix[1, 0], matrix[0, 0])) < MOTION.max_roll_step
    head, matrix = _head_step(carphone, radians=0.25, enlarge=enlarge)
    assert matrix is None and head.points is None


def test_the_head_tracker_measures_a_shift_on_hd_footage_in_frame_pixels(carphone):
    """On the frame enlarged seven times (halved grey windows) a shift of 7.5 frame pixels is
    measured as 7.5 frame pixels, not in the halved window's pixels."""
    image = cv2.resize(first_frame(carphone), None, fx=7, fy=7, interpolation=cv2.INTER_CUBIC)
    face = detect_face(image).int_box
    head = HeadTracker()
    assert head.seed(image, face) and head.grey.halvings == 1
    moved = cv2.warpAffine(image, np.float32([[1, 0, 7.5], [0, 1, -3.0]]), image.shape[1::-1])
    matrix = head.update(moved)
    assert matrix is not None
    # (Within 0.4 of these enlarged pixels: 0.06 of the clip's own.)
    np.testing.assert_allclose(matrix[:, 2], [7.5, -3.0], atol=0.4)
    np.testing.assert_allclose(matrix[:, :2], np.eye(2), atol=0.005)


def test_the_tracker_renews_head_features_before_they_run_out(dev_data):
    """RANSAC drops features on every frame; new ones are picked on the frame where fewer
    than MIN_FEATURES are left, its motion measured, so no frame's head motion is lost
    waiting for the features to fail: the face moves with the head on every frame of the
    tpsmm clip (waiting, frames 22, 62 and 97 kept the last frame's pose, and it drifted)."""
    from liptrack.analysis.tracker import Tracker

    tracker = Tracker()
    clip = dev_data / "tpsmm_driving.mp4"
    geometries = [tracker.track(f.image).face_geometry for f in open_footage(clip)]
    assert all(g is not None for g in geometries)
    still = [i for i in range(1, len(geometries)) if geometries[i] == geometries[i - 1]]
    assert not still, f"frames without the head's motion: {still}"


def test_the_detector_ships_inside_the_package_with_its_licence():
    """YuNet's model is a file of the package (no download), with its MIT licence and its
    provenance beside it, and is the copy the provenance names."""
    import hashlib

    from liptrack.analysis.face import MODEL

    folder = MODEL.parent
    assert MODEL.is_file() and MODEL.stat().st_size == 232_589
    digest = hashlib.sha256(MODEL.read_bytes()).hexdigest()
    assert digest in (folder / "README.md").read_text()
    licence = (folder / "LICENSE-YuNet").read_text()
    assert "MIT License" in licence and "Shiqi Yu" in licence and "Permission is hereby granted" in licence


def test_a_mouth_s_turn_is_measured_from_the_face_s_line():
    # A face rolled 20 degrees: eyes and detected corners on lines turned by it.
    roll = np.radians(20.0)
    along, down = np.array([np.cos(roll), np.sin(roll)]), np.array([-np.sin(roll), np.cos(roll)])
    centre = np.array([200.0, 200.0])
    landmarks = [centre + 60 * u - 80 * down for u in (-along, along)]
    landmarks += [centre - 20 * down, centre - 40 * along, centre + 40 * along]
    prior = MouthPrior.from_landmarks(np.array(landmarks))

    def corners(degrees):
        a = np.radians(degrees)
        d = 45 * np.array([np.cos(a), np.sin(a)])
        return {"corner_left": tuple(centre - d), "corner_right": tuple(centre + d)}

    assert prior.turn(corners(20.0)) == pytest.approx(0.0, abs=1e-9)
    assert prior.turn(corners(35.0)) == pytest.approx(15.0)
    assert prior.turn(corners(5.0)) == pytest.approx(15.0)  # either way


def test_a_tilted_head_is_looked_at_again_turned_level(rendered):
    """The rendered face turned by 30 degrees: YuNet's own look puts the mouth corners off and
    the roll short of the head's; the look at the face turned level by that roll puts them
    nearer the true corners (the render's truth, turned alike) and the roll nearer 30 degrees.
    A face tilted less than DetectorParams.level_roll is looked at once, as before."""
    video, truth_path = rendered
    image = first_frame(video)
    truth = json.loads(truth_path.read_text())["frames"][0]["points"]
    corners = np.array([truth["corner_left"], truth["corner_right"]])
    width = np.linalg.norm(corners[1] - corners[0])
    once = replace(DETECTOR, level_roll=math.inf)
    turned_image, m = turned(image, 30.0, cv2.BORDER_REPLICATE)
    true_corners = corners @ m[:, :2].T + m[:, 2]
    direct, level = detect_face(turned_image, params=once), detect_face(turned_image)

    def corner_error(face):
        return np.linalg.norm(face.landmarks[3:5] - true_corners, axis=1).mean() / width

    assert math.degrees(direct.roll) > -28.0  # short of the head's -30 (the image's y down)
    assert abs(math.degrees(level.roll) + 30.0) < abs(math.degrees(direct.roll) + 30.0)
    assert corner_error(level) < 0.8 * corner_error(direct), (corner_error(level), corner_error(direct))
    assert corner_error(level) < 0.12
    # Below the threshold nothing changes.
    slight, _ = turned(image, 8.0, cv2.BORDER_REPLICATE)
    assert np.array_equal(detect_face(slight).landmarks, detect_face(slight, params=once).landmarks)

"""The tracker on the real development footage and photos (skipped when absent)."""

import json

import cv2
import numpy as np
import pytest

from liptrack.analysis.corners import CornerParams
from liptrack.analysis.tracker import Tracker, TrackerParams
from liptrack.bench.metrics import compare_tracks, point_errors, points_from_ibug68, read_pts
from liptrack.io.footage import open_footage

GRID = ("grid_bbaf2n.mpg", "grid_lbax4n.mpg")


def _reference(video):
    """The reference landmarker's track of a dev clip (beside it, in ``reference/``)."""
    return json.loads((video.parent / "reference" / (video.stem + ".dlib68.json")).read_text())


@pytest.mark.parametrize("clip", GRID)
def test_grid_clips_agree_with_the_reference_landmarker(dev_data, clip):
    footage = open_footage(dev_data / clip)
    tracker = Tracker(fps=footage.fps)
    frames = [tracker.track(f.image, f.index, f.time).to_json() for f in footage]
    reference = _reference(dev_data / clip)
    cmp = compare_tracks({"frames": frames}, reference)
    assert len(frames) == 75
    # Regression bounds, looser than the benchmark's targets (see scripts/benchmark_tracker.py).
    assert len(cmp["lost"]) <= 2
    assert np.nanmedian(cmp["errors"]) < 8.0


@pytest.mark.parametrize("clip", GRID)
def test_grid_faps_start_neutral_and_open(dev_data, clip):
    from liptrack.app.session import track_footage

    doc = track_footage(open_footage(dev_data / clip)).document
    first, last = doc["calibration"]["frames"]
    faps = np.array([[f["faps"][str(k)] for k in (3, 5, 52)] for f in doc["frames"]])
    assert np.abs(faps[first : last + 1]).max() < 150
    assert faps[:, 0].max() > 150 and faps[:, 1].min() < -150 and faps[:, 2].min() < -150


def test_photos_are_found(dev_data):
    errors = []
    for photo in sorted(dev_data.glob("300w_*.jpg")):
        result = Tracker().track(cv2.imread(str(photo)))
        assert result.tracked, (photo.name, result.reason)
        truth = points_from_ibug68(read_pts(photo.with_suffix(".pts")))
        errors.append(np.mean(list(point_errors(result.points, truth).values())))
    # At least two of the three photos are tracked to within 15 % of the mouth width.
    assert sorted(errors)[1] < 15.0, errors


def test_the_dev_photos_faces_nobody_tuned_on(dev_data):
    """Every annotated photo of photos/ tracked as `liptrack track photos --stills` does: the
    distribution of the six-point error, bounds a little looser than measured (median 6.6 %,
    73 % under 10 %, 3 % beyond 25 % or lost: see scripts/benchmark_corpus.py), so a change that
    costs the corpus fails here even where it helps one photo."""
    from liptrack.app.session import RunOptions, track_footage

    folder = dev_data / "photos"
    run = track_footage(open_footage(folder), RunOptions(animation=None, feedback=None, stills=True))
    errors = []
    for result in run.results:
        truth = points_from_ibug68(read_pts(folder / result.source.replace(".jpg", ".pts")))
        errors.append(
            np.mean(list(point_errors(result.points, truth).values())) if result.tracked else np.inf
        )
    errors = np.array(errors)
    assert len(errors) == 150
    assert np.median(errors) < 7.5
    assert np.mean(errors < 10.0) > 0.68
    assert np.mean(errors > 25.0) < 0.06


def test_a_photo_looked_at_both_ways_is_nearer_its_annotation(dev_data):
    """Tracker.track_still (as `--stills` runs every photo: as it is and mirrored, weighed by
    the face) against one look per photo: the median over the dev photos is lower, the 90th
    percentile about the same (measured 6.32 -> 5.97 % and 13.21 -> 13.35 %; before a first
    sight's two looks were averaged, 6.10 -> 5.81 and 14.29 -> 13.51 with the top level's three)."""
    from liptrack.analysis.corners import reported_corners
    from liptrack.app.session import RunOptions, track_footage

    folder = dev_data / "photos"
    run = track_footage(open_footage(folder), RunOptions(animation=None, feedback=None, stills=True))
    both, once = [], []
    for result in run.results:
        picture = folder / result.source
        truth = points_from_ibug68(read_pts(picture.with_suffix(".pts")))
        single = Tracker(TrackerParams(mirrored_looks=False)).track(cv2.imread(str(picture)))
        for errors, r in ((both, result), (once, single)):
            points = r.points if r is result or not r.tracked else reported_corners(r.points, CornerParams())
            errors.append(np.mean(list(point_errors(points, truth).values())) if r.tracked else np.inf)
    assert np.median(both) < np.median(once) - 0.1, (np.median(both), np.median(once))
    assert np.percentile(both, 90) < np.percentile(once, 90) + 0.3


def test_the_reported_corners_lie_nearer_the_annotated_ones(dev_data):
    """CornerParams.reported_inward and reported_down against the line's ends themselves, on
    the dev photos: the corners' median error is lower (measured 5.41 / 5.17 against 5.65 /
    5.08 % of the mouth width, both corners together 5.3 against 5.4)."""
    from dataclasses import replace

    from liptrack.analysis.tracker import TrackerParams
    from liptrack.app.session import RunOptions, track_footage

    folder = dev_data / "photos"
    at_the_line = TrackerParams(
        corners=replace(TrackerParams().corners, reported_inward=0.0, reported_down=0.0)
    )
    medians = []
    for params in (TrackerParams(), at_the_line):
        options = RunOptions(tracker=params, animation=None, feedback=None, stills=True)
        errors = []
        for result in track_footage(open_footage(folder), options).results:
            if result.tracked:
                truth = points_from_ibug68(read_pts(folder / result.source.replace(".jpg", ".pts")))
                errors += [point_errors(result.points, truth)[n] for n in ("corner_left", "corner_right")]
        medians.append(np.median(errors))
    assert medians[0] < medians[1] - 0.05, medians


@pytest.mark.parametrize(
    "clip", ("clips/styletalk_sad_emotion_clip1.mp4", "clips/xportrait_driving_video.mp4")
)
def test_a_track_smoothed_over_time_is_nearer_the_reference(dev_data, clip):
    """dynamics.PointSmoother (RunOptions.smoothing) against each frame's points as found, on
    the two clips whose mouth most often flips for a frame or two: the median and the mean of
    the frames lower, and styletalk's 90th percentile (measured: styletalk 9.46 -> 8.15 %,
    mean 9.89 -> 8.99, 90th percentile 15.33 -> 13.65; xportrait 9.30 -> 8.38, mean 10.02 ->
    9.85, 90th percentile 15.15 -> 16.19. xportrait's head moves faster than its features
    follow on 9 of its 60 frames; before those frames' faces were detected again its 90th
    percentile was 26.07 -> 24.29, the smoother mending flips the detections now prevent)."""
    from liptrack.app.session import RunOptions, track_footage

    video = dev_data / clip
    reference = _reference(video)
    errors = []
    for smoothing in (True, False):
        doc = track_footage(open_footage(video), RunOptions(animation=None, smoothing=smoothing)).document
        errors.append(np.nanmean(compare_tracks(doc, reference)["errors"], axis=1))
    assert np.nanmedian(errors[0]) < np.nanmedian(errors[1]) - 0.15
    assert np.nanmean(errors[0]) < np.nanmean(errors[1]) - 0.1
    if "styletalk" in clip:
        assert np.nanpercentile(errors[0], 90) < np.nanpercentile(errors[1], 90) - 1.0


def test_clips_looked_at_both_ways_are_nearer_the_reference(dev_data):
    """`--both-ways` (RunOptions.both_ways: every frame looked at mirrored too by a second
    tracker) against one look, over the top level's three clips and four of clips/: their
    frames' median is lower and their 90th percentile no higher (measured 4.67 -> 4.56 % and
    8.02 -> 7.84 %; the whole corpus' clips 4.90 -> 4.63 % median, but its frames' 90th
    percentile 10.07 -> 10.42), and no frame is lost. (One look already looks at a mouth the
    face doubts mirrored, which took most of the gain, and the tail's, on the first five.)"""
    from liptrack.app.session import RunOptions, track_footage

    clips = (*GRID, "tpsmm_driving.mp4", "clips/sadtalker_RD_Radio34_000.mp4")
    clips += ("clips/sadtalker_WDA_AlexandriaOcasioCortez_000.mp4", "clips/dpe_d.mp4")
    clips += ("clips/dreamtalk_W011_front_neutral_level1_001.mp4",)
    pooled = {}
    for both_ways in (True, False):
        errors = []
        for clip in clips:
            video = dev_data / clip
            reference = _reference(video)
            doc = track_footage(open_footage(video), RunOptions(animation=None, both_ways=both_ways)).document
            cmp = compare_tracks(doc, reference)
            assert not cmp["lost"], clip
            errors += np.nanmean(cmp["errors"], axis=1).tolist()
        pooled[both_ways] = np.array(errors)
    assert np.median(pooled[True]) < np.median(pooled[False]) - 0.05
    assert np.percentile(pooled[True], 90) < np.percentile(pooled[False], 90) + 0.3


@pytest.mark.parametrize(
    "clip",
    (*GRID, "tpsmm_driving.mp4", "clips/sadtalker_RD_Radio34_000.mp4", "clips/styleheat_demo_video.mp4"),
)
def test_the_feedback_loop_never_makes_a_dev_clip_worse(dev_data, clip):
    """As `liptrack track` runs it (the loop on), against the chain alone, the median error of
    the frames within 0.2 % of the mouth width (issue 19's bound; the two clips from clips/ were
    made worse by 0.5 and 0.1 before corrections had to be borne out by the neighbouring frames):
    a clip whose neutral is no model of the speaker's lips must be left as the chain tracked it."""
    from liptrack.app.session import RunOptions, track_footage

    video = dev_data / clip
    reference = _reference(video)

    def median(**kw):
        doc = track_footage(open_footage(video), RunOptions(animation=None, **kw)).document
        return float(np.nanmedian(compare_tracks(doc, reference)["errors"]))

    assert median() <= median(feedback=None) + 0.2


def _with_prior(**fields):
    """The tracker's default parameters with the prior's ``fields`` changed, looking once (no
    mirrored look at a first sight: these tests weigh one look's rules)."""
    from dataclasses import replace

    from liptrack.analysis.tracker import TrackerParams

    return TrackerParams(prior=replace(TrackerParams().prior, **fields), mirrored_looks=False)


@pytest.mark.parametrize("clip", ("clips/styletalk_sad_emotion_clip1.mp4", "clips/pcavs_00473.mp4"))
def test_a_track_drifting_from_the_face_s_landmarks_is_looked_for_afresh(dev_data, clip):
    """Pale lips on ruddy, folded skin: the lip map runs into a fold of the chin and a followed
    mouth slides down along it. A tracked mouth further from where the landmarks put it than
    nearly any real mouth (PriorParams.track_deviation) is looked for afresh; without that
    check (an unreachable limit) the track's frames beyond 15 % of the mouth width are more
    (measured, the chain alone: styletalk 103 against 126 of 210, median 14.8 against 18.0 %;
    pcavs_00473 35 against 64 of 158, median 10.1 against 11.7 %)."""
    video = dev_data / clip
    reference = _reference(video)

    def errors(params):
        footage = open_footage(video)
        tracker = Tracker(params, fps=footage.fps)
        frames = [tracker.track(f.image, f.index, f.time).to_json() for f in footage]
        return np.nanmean(compare_tracks({"frames": frames}, reference)["errors"], axis=1)

    checked = errors(_with_prior())
    unchecked = errors(_with_prior(track_deviation=np.inf))
    assert np.isfinite(checked).all()  # nothing lost
    assert np.mean(checked > 15.0) < np.mean(unchecked > 15.0), (
        np.mean(checked > 15),
        np.mean(unchecked > 15),
    )
    assert np.median(checked) < np.median(unchecked)


def _photo_error(path, **prior) -> float:
    """A photo's six-point error (% of its annotated mouth width), tracked with the prior's
    fields ``prior`` changed."""
    result = Tracker(_with_prior(**prior)).track(cv2.imread(str(path)))
    assert result.tracked
    truth = points_from_ibug68(read_pts(path.with_suffix(".pts")))
    return np.mean(list(point_errors(result.points, truth).values()))


@pytest.mark.parametrize("photo", ("helen_trainset_2229778733_3.jpg", "helen_trainset_2083979194_1.jpg"))
def test_a_zoomed_look_that_strays_from_the_face_is_not_taken(dev_data, photo):
    """A first sight is analysed again zoomed on the box just found; on these two photos the
    zoomed look runs off the mouth (up toward the nose on a wide smile, along a tilted line on
    dark lips) further from where the landmarks put it than a tracked mouth may be, and the
    first look is kept instead of the two averaged (measured: 16.3 -> 15.0 % and 10.0 -> 8.3;
    taken alone, before the two looks were averaged, the zoomed look was 33.1 and 15.9 %)."""
    path = dev_data / "photos" / photo
    # An unreachable limit takes every zoomed look (a still has no tracked frame to check).
    unchecked = _photo_error(path, track_deviation=np.inf)
    assert _photo_error(path) < min(20.0, unchecked - 1.0)


def test_a_first_sight_turned_from_the_face_s_line_is_weighed_against_the_template(dev_data):
    """On this photo (a moustache, a beard) the lip map's mouth turns 10 degrees from the
    face's line (annotated mouths stay within 8.7) though it lies near where the landmarks put
    it; the lips started from the template too follow the face's line and are kept (measured:
    21.5 -> 11.8 %)."""
    path = dev_data / "photos" / "helen_trainset_2279324750_1.jpg"
    unchecked = _photo_error(path, max_turn=np.inf)
    assert _photo_error(path) < min(15.0, 0.7 * unchecked)


def test_a_small_face_is_enlarged_before_the_detector_s_near_look(dev_data):
    """Every eighth dev photo reduced to 0.3 of its size (faces of about 120 pixels): YuNet's
    mouth corners are nearer the annotated ones when the crop around the face is enlarged to
    DetectorParams.fine_width (measured on all 153: 11.6 -> 9.0 % of the mouth width; on these
    19, 13.5 -> 9.0)."""
    from dataclasses import replace

    from liptrack.analysis.face import DETECTOR, detect_face

    as_found = replace(DETECTOR, max_enlarge=1.0)
    errors = {"enlarged": [], "as found": []}
    for photo in sorted((dev_data / "photos").glob("*.jpg"))[::8]:
        truth = points_from_ibug68(read_pts(photo.with_suffix(".pts")))
        corners = (np.array([truth["corner_left"], truth["corner_right"]]) + 0.5) * 0.3 - 0.5
        width = np.linalg.norm(corners[1] - corners[0])
        small = cv2.resize(cv2.imread(str(photo)), None, fx=0.3, fy=0.3, interpolation=cv2.INTER_AREA)
        for name, params in (("enlarged", DETECTOR), ("as found", as_found)):
            face = detect_face(small, params=params)
            assert face is not None, photo.name
            errors[name].append(np.linalg.norm(face.landmarks[3:5] - corners, axis=1).mean() / width)
    assert np.median(errors["enlarged"]) < 0.9 * np.median(errors["as found"]), errors


def test_a_head_moved_faster_than_its_features_follow_is_detected_again(dev_data):
    """skyreels: the speaker turns and rolls her head fast (frames 510-530), faster than the
    head tracker's similarity follows (motion.HeadTracker gives up on a step beyond
    max_scale_step / max_roll_step), and the face's landmarks stayed where the last frame had
    them: with the face detected only every redetect_every frames, frame 527's mouth was
    lost ("a mouth corner far from the face's") while the reference has a face there. A frame
    whose head could not be followed has its face detected afresh: no frame is lost."""
    video = dev_data / "clips" / "skyreels_driving_video_2.mp4"
    reference = _reference(video)
    with_face = {r["frame"] for r in reference["frames"] if r["status"] == "tracked"}
    footage = open_footage(video)
    tracker = Tracker(fps=footage.fps)
    lost = [
        (f.index, r.reason)
        for f in footage
        for r in [tracker.track(f.image, f.index, f.time)]
        if not r.tracked and f.index in with_face
    ]
    assert len(with_face) == footage.frame_count
    assert not lost, lost


def test_a_closed_mouth_whose_lips_the_lip_map_leaves_out_is_not_shown_open(dev_data):
    """pcavs_00098: a bearded speaker whose pale lips the lip map leaves out in the mouth's
    middle. A column there held no lip pixel: all gap, taken for the opening, so the lips measured no
    thickness, the inner contour started on the outer one and the mouth was shown open (inner
    lips more than SHOWN_OPEN of the width further apart than the reference's) on 108 of its
    137 closed frames (the chain alone). The lips are what lies between the column's opening
    pixels (the dark line where they meet) and the outer curves: 19 of 137."""
    from liptrack.bench.metrics import SHOWN_OPEN, is_closed, opening

    video = dev_data / "clips" / "pcavs_00098.mp4"
    reference = _reference(video)
    truth = {r["frame"]: r["points"] for r in reference["frames"] if r["status"] == "tracked"}
    footage = open_footage(video)
    tracker = Tracker(fps=footage.fps)
    shown_open = []
    for f in footage:
        r = tracker.track(f.image, f.index, f.time)
        if r.tracked and f.index in truth and is_closed(truth[f.index]):
            t = truth[f.index]
            shown_open.append(opening(r.points, t) > opening(t, t) + SHOWN_OPEN)
    assert len(shown_open) > 100
    assert np.mean(shown_open) < 0.25, (sum(shown_open), len(shown_open))

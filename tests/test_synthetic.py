"""The synthetic bench: FAP sequences, exact truth (with occlusion), and a real Cycles render."""

import json

import cv2
import numpy as np
import pytest

from liptrack.app.session import track_footage
from liptrack.bench.metrics import compare_tracks
from liptrack.bench.synthetic import (
    CONDITIONS,
    FPS,
    SyntheticClip,
    degrade,
    sequence_numbers,
    viseme_sequence,
)
from liptrack.io.footage import open_footage
from liptrack.model.camera import PinholeCamera
from liptrack.model.rig import load_rig


@pytest.fixture(scope="module")
def rig():
    return load_rig()


def test_sequence_starts_neutral_then_speaks():
    faps, labels = viseme_sequence()
    col = {n: i for i, n in enumerate(sequence_numbers())}
    assert len(faps) >= 100 and labels[:12] == ["neutral"] * 12
    assert np.abs(faps[:12]).max() == 0  # a closed, neutral start
    jaw, stretch = faps[:, col[3]], faps[:, col[53]]
    assert jaw.max() > 300  # open vowels
    assert stretch.min() < -150 and stretch.max() > 150  # rounded and spread
    # Every closure on p, b, m reaches a closed jaw.
    segments, start = [], None
    for i, s in enumerate(labels + ["end"]):
        if start is not None and s != labels[start]:
            segments.append((start, i))
            start = None
        if start is None and s in "pbm":
            start = i
    assert len(segments) >= 5 and all(jaw[a:b].min() < 1 for a, b in segments)
    # Closed lips touch, they never pass through each other: the inner gap is never negative.
    gap = -faps[:, col[5]] - faps[:, col[4]]
    assert gap.min() >= 0


def test_truth_is_the_projected_rig(rig):
    clip = SyntheticClip.build(rig, CONDITIONS["clean"], frames=30)
    truth = clip.truth("x.mp4")
    assert truth["format"] == "liptrack.track/1" and (truth["width"], truth["height"], truth["fps"]) == (
        360,
        288,
        FPS,
    )
    neutral = truth["frames"][0]["points"]
    assert neutral["inner_upper"] == neutral["inner_lower"]  # the mouth is closed
    assert neutral["corner_left"][0] < neutral["outer_upper"][0] < neutral["corner_right"][0]
    width = neutral["corner_right"][0] - neutral["corner_left"][0]
    assert 45 < width < 90  # the face about 150 pixels wide
    opened = max(truth["frames"], key=lambda f: f["faps"]["3"])
    assert opened["points"]["inner_lower"][1] - opened["points"]["inner_upper"][1] > 5
    assert not opened["occluded"]


def test_occluded_points_are_flagged(rig):
    clip = SyntheticClip.build(rig, CONDITIONS["clean"], frames=1)
    # From far to the face's left, the right corner hides behind the lips and cheek.
    clip.camera = PinholeCamera.looking_at(
        [0.5, -0.12, -0.03], [0.0, -0.09, -0.04], width=360, height=288, focal=600
    )
    occluded = clip.truth("x.mp4")["frames"][0]["occluded"]
    assert "corner_left" in occluded and "corner_right" not in occluded


def test_head_motion_moves_the_truth(rig):
    still = SyntheticClip.build(rig, CONDITIONS["clean"], frames=40).truth("a")
    moving = SyntheticClip.build(rig, CONDITIONS["head_motion"], frames=40).truth("b")
    assert still["frames"][5]["points"] == moving["frames"][5]["points"]  # still during the neutral start
    d = np.subtract(
        still["frames"][30]["points"]["corner_left"], moving["frames"][30]["points"]["corner_left"]
    )
    assert np.hypot(*d) > 1.0


def test_degrade_adds_noise_and_compression():
    from liptrack.bench.synthetic import Condition

    image = np.full((64, 64, 3), 128, np.uint8)
    noisy = degrade(image, Condition(noise=4.0), 3)
    assert 3.0 < np.std(noisy.astype(float) - 128) < 5.0
    np.testing.assert_array_equal(noisy, degrade(image, Condition(noise=4.0), 3))  # deterministic
    ramp = np.tile(np.linspace(0, 255, 64, dtype=np.uint8)[None, :, None], (64, 1, 3))
    squeezed = degrade(ramp, Condition(jpeg_quality=20), 0)
    assert 0 < np.abs(squeezed.astype(int) - ramp).mean() < 10  # lossy, but the same picture
    np.testing.assert_array_equal(degrade(image, CONDITIONS["clean"], 3), image)


def test_cycles_render_and_truth(rendered):
    video, truth_path = rendered
    cap = cv2.VideoCapture(str(video))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 14
    ok, frame = cap.read()
    assert ok and frame.shape == (288, 360, 3)
    truth = json.loads(truth_path.read_text())
    assert len(truth["frames"]) == 14
    # The lips are where the truth says: redder (lower LUX hue) than the skin around them.
    from liptrack.analysis.lux import lux

    p = truth["frames"][0]["points"]
    _, hue, _ = lux(frame)
    lip = hue[int(p["outer_upper"][1]) + 2 : int(p["outer_lower"][1]) - 1, int(p["outer_upper"][0])]
    cheek = hue[int(p["corner_left"][1]), int(p["corner_left"][0]) - 25]
    assert lip.mean() < cheek - 10


def test_tracker_on_the_render(rendered):
    video, truth_path = rendered
    run = track_footage(open_footage(video))
    cmp = compare_tracks(run.document, json.loads(truth_path.read_text()))
    assert not cmp["lost"]
    assert np.nanmean(cmp["errors"]) < 8.0

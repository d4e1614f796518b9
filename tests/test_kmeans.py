import numpy as np
import pytest
from conftest import LIP, SKIN, drawn_mouth, face_box_for

from liptrack.analysis.face import Face, MouthPrior
from liptrack.analysis.kmeans import (
    BACKGROUND,
    FACE,
    LIPS,
    classify,
    face_centres,
    face_hue,
    hue_features,
    initial_centres,
)
from liptrack.analysis.lux import lux
from liptrack.errors import AnalysisError


def three_regions(lip=150.0, face=200.0, seed=0):
    rng = np.random.default_rng(seed)
    hue = np.full((90, 120), face, np.float32)
    hue[:, :20] = 255.0  # background at the side
    hue[50:65, 40:90] = lip  # a horizontal mouth
    hue += rng.normal(0, 2.0, hue.shape).astype(np.float32)
    np.minimum(hue, 255, out=hue)
    truth = np.full(hue.shape, FACE, np.uint8)
    truth[:, :20] = BACKGROUND
    truth[50:65, 40:90] = LIPS
    return hue, truth


def test_features_are_the_neighbourhood_mean_and_largest_deviation():
    hue = np.zeros((7, 7), np.float32)
    hue[3, 3] = 90.0
    mean, dev = hue_features(hue, 3)
    assert mean[3, 3] == pytest.approx(10.0, abs=1e-4)
    assert dev[3, 3] == pytest.approx(80.0, abs=1e-4)  # 90 - 10
    assert mean[0, 0] == pytest.approx(0.0, abs=1e-4) and dev[0, 0] == pytest.approx(0.0, abs=1e-4)


def test_face_hue_is_the_histogram_mode():
    hue, _ = three_regions()
    assert abs(face_hue(hue) - 200.0) < 1.5
    centres = initial_centres(hue)
    assert centres[0, 0] < centres[1, 0] < centres[2, 0] == 255.0


def test_three_classes_are_recovered():
    hue, truth = three_regions()
    classes, centres = classify(hue)
    inner = np.zeros_like(truth, bool)
    inner[3:-3, 3:-3] = True
    # Away from region borders (where the neighbourhood mixes classes) every pixel is right.
    edges = np.abs(np.diff(truth.astype(int), axis=0, prepend=truth[:1])) + np.abs(
        np.diff(truth.astype(int), axis=1, prepend=truth[:, :1])
    )
    far = inner & (np.convolve(edges.ravel(), np.ones(1), "same").reshape(edges.shape) == 0)
    from scipy.ndimage import binary_dilation  # scipy comes with scikit-video

    far &= ~binary_dilation(edges > 0, iterations=3)
    assert (classes[far] == truth[far]).mean() > 0.99
    assert abs(centres[LIPS, 0] - 150) < 10 and abs(centres[FACE, 0] - 200) < 3


def test_classes_follow_a_lighting_change_from_a_warm_start():
    hue, truth = three_regions()
    _, centres = classify(hue)
    darker, _ = three_regions(lip=135.0, face=185.0, seed=1)
    classes, moved = classify(darker, centres)
    assert abs(moved[LIPS, 0] - 135) < 10 and abs(moved[FACE, 0] - 185) < 3
    assert (classes[55:60, 50:80] == LIPS).all()


def test_a_drifted_warm_start_is_abandoned():
    hue, truth = three_regions()
    drifted = np.array([[199.0, 2.0], [230.0, 2.0], [255.0, 0.0]], np.float32)
    classes, centres = classify(hue, drifted)
    assert (classes == LIPS).mean() < 0.2
    assert abs(centres[LIPS, 0] - 150) < 10


def test_the_lloyd_steps_are_lloyds_on_weighted_bins():
    """The compiled steps against Lloyd's algorithm written out with numpy: the same labels
    (nearest centre, the first of equals) and centres (weighted means; background pinned)."""
    from liptrack.analysis.kmeans import lloyd_steps

    rng = np.random.default_rng(4)
    m = np.concatenate([rng.normal(160, 6, 80), rng.normal(200, 4, 300), np.full(20, 255.0)])
    d = np.abs(rng.normal(0, 6, m.size))
    weight = rng.integers(1, 30, m.size).astype(np.float64)
    c = np.array([[150.0, 4.0], [210.0, 2.0], [255.0, 0.0]])
    labels, centres = lloyd_steps(m, d, weight, c, np.ones(2), 20, 1e-9)
    x, expected = np.stack([m, d], axis=1), c.copy()
    for _ in range(20):
        near = np.argmin(((x[:, None, :] - expected[None]) ** 2).sum(axis=2), axis=1)
        new = expected.copy()
        for k in (LIPS, FACE):
            new[k] = (x[near == k] * weight[near == k, None]).sum(axis=0) / weight[near == k].sum()
        if np.abs(new - expected).max() < 1e-9:
            break
        expected = new
    np.testing.assert_array_equal(labels, near)
    np.testing.assert_allclose(centres, expected, atol=1e-6)
    assert 155 < centres[LIPS, 0] < 165 and 195 < centres[FACE, 0] < 205


def test_a_hue_map_outside_its_range_is_refused_not_binned():
    """The compiled histogram indexes its counts by the features: a NaN (or a hue beyond
    255) raises the chain's AnalysisError, which the tracker makes a lost frame."""
    hue, _ = three_regions()
    hue[40, 60] = np.nan
    with pytest.raises(AnalysisError, match="outside"):
        classify(hue)


def test_the_classes_start_from_this_faces_own_lips_and_cheeks():
    """On a drawn mouth, the face's own samples (between the mouth corners, the cheeks beside
    them) give the lip and face centres the lip and skin colours' hues, whatever share of the
    region each covers; the histogram's start (initial_centres) only knows the skin's."""
    img, truth = drawn_mouth()
    prior = MouthPrior.of(Face.from_box(face_box_for(truth)))
    _, hue, _ = lux(img)
    ys, xs = np.mgrid[0 : hue.shape[0], 0 : hue.shape[1]]
    centres = face_centres(hue, prior.to_mouth(xs, ys))
    (_, skin_hue, _), (_, lip_hue, _) = (lux(np.array([[colour]], np.uint8)) for colour in (SKIN, LIP))
    assert abs(centres[FACE, 0] - skin_hue[0, 0]) < 2.0
    assert abs(centres[LIPS, 0] - lip_hue[0, 0]) < 4.0
    assert centres[BACKGROUND, 0] == 255.0
    # Without samples (no grid) the histogram's start.
    np.testing.assert_allclose(face_centres(hue, None), initial_centres(hue))

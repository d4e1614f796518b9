"""Reductions by halving (2 x 2 means), and the regions of interest reduced through them on HD
footage: the pixels they reduce averaged, not skipped, and at the places the maps say."""

import numpy as np
import pytest

from liptrack.analysis.resample import halve, halvings_below, turned_region


def test_a_halving_is_the_mean_of_each_2x2_block_and_leaves_out_an_odd_edge():
    image = np.random.default_rng(1).integers(0, 256, (37, 50, 3), dtype=np.uint8)
    halved = halve(image, 1)
    assert halved.shape == (18, 25, 3)
    means = image[:36].astype(float).reshape(18, 2, 25, 2, 3).mean(axis=(1, 3))
    assert np.abs(halved - means).max() <= 0.5  # rounded to the nearest level
    twice = halve(image, 2)
    assert twice.shape == (9, 12, 3)
    assert halve(image, 0) is image


@pytest.mark.parametrize(
    ("scale", "times"), [(1.6, 0), (1.0, 0), (0.6, 0), (0.5, 1), (0.3, 1), (0.25, 2), (0.2, 2), (0.1, 3)]
)
def test_a_reduction_starts_with_the_halvings_that_leave_a_factor_above_a_half(scale, times):
    assert halvings_below(scale) == times
    assert 0.5 < scale * 2**times <= 1.0 or scale > 1.0


def _turned(frame, scale=0.2, tilt=0.1):
    """The region of interest turned by ``tilt`` about (550, 550) around a 300 x 100 pixel
    mouth with margins of 0.3 of its width (90 pixels), at ``scale`` (an HD face about 750
    pixels wide)."""
    return turned_region(frame, scale, tilt, (550.0, 550.0), (300.0 + 2 * 90, 100.0 + 2 * 90))


def test_a_turned_hd_region_averages_the_pixels_it_reduces():
    """Noise on an HD frame reduced five times: each working pixel is a mean of about 25 of
    the frame's (a standard deviation of about a fifth), not a bilinear sample of four of
    them, which would keep most of the noise to alias into the hue."""
    rng = np.random.default_rng(0)
    frame = np.clip(128 + rng.normal(0, 20, (864, 1080, 3)), 0, 255).astype(np.uint8)
    image, _, _ = _turned(frame)
    assert image.shape[:2] == (round((100 + 2 * 90) * 0.2), round((300 + 2 * 90) * 0.2))
    assert float(image.std()) < 8.0, image.std()


def test_a_turned_hd_region_maps_frame_places_to_its_pixels():
    """A bright square drawn on an HD frame lies, in the turned region reduced through
    halvings, where the region's map from frame pixels puts it."""
    frame = np.zeros((864, 1080, 3), np.uint8)
    frame[571:590, 611:630] = 255  # centred on (620, 580)
    image, to_frame, to_work = _turned(frame)
    grey = image[..., 1].astype(float)
    ys, xs = np.mgrid[0 : grey.shape[0], 0 : grey.shape[1]]
    centroid = np.array([(xs * grey).sum(), (ys * grey).sum()]) / grey.sum()
    expected = np.array(to_work(620.0, 580.0), float)
    np.testing.assert_allclose(centroid, expected, atol=0.3)
    np.testing.assert_allclose(np.array(to_frame(*expected), float), [620.0, 580.0], atol=1e-6)

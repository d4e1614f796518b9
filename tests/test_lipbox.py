import cv2
import numpy as np
import pytest

from liptrack.analysis.lipbox import MFilterParams, follow_mouth, locate_mouth, m_filter, m_filter_loop


def ellipse(mask, centre, axes):
    cv2.ellipse(mask, centre, axes, 0, 0, 360, 1, -1)
    return mask


def test_the_filter_is_eq3_computed_by_hand():
    """Eq. 3 on two rows: along the first, M = 1, 1 + 0.95, 1 + 0.95 x 1.95; the second row's
    pixels add their upper neighbours' M with the small upper coefficients."""
    lip = np.array([[1, 1, 1], [1, 1, 0]], bool)
    a = MFilterParams()
    m10 = 1 + a.up * 1.0 + a.upper_right * 1.95
    m11 = 1 + a.left * m10 + a.upper_left * 1.0 + a.up * 1.95 + a.upper_right * 2.8525
    np.testing.assert_allclose(m_filter(lip), [[1.0, 1.95, 2.8525], [m10, m11, 0.0]], rtol=1e-6)


def test_the_compiled_filter_equals_the_same_loop_in_plain_python():
    from numba import njit

    plain = getattr(m_filter_loop, "py_func", m_filter_loop)  # interpreted, or swapped for numba's
    compiled = njit(plain)
    rng = np.random.default_rng(3)
    a = MFilterParams()
    for density in (0.3, 0.6, 0.9):
        lip = rng.random((23, 31)) < density
        lip[[0, 5, 6, 12, 22]] = False  # rows without lip pixels between and after lip rows
        args = (lip, a.left, a.upper_left, a.up, a.upper_right)
        np.testing.assert_allclose(compiled(*args), plain(*args), rtol=1e-6)
        np.testing.assert_allclose(m_filter(lip), plain(*args), rtol=1e-6)


def test_non_lip_pixels_are_zero_and_isolated_pixels_one():
    lip = np.zeros((5, 5), bool)
    lip[2, 2] = True
    m = m_filter(lip)
    assert m[2, 2] == pytest.approx(1.0) and m.sum() == pytest.approx(1.0)


def test_the_mouth_wins_over_an_ear_of_the_same_area():
    mask = np.zeros((120, 160), np.uint8)
    ellipse(mask, (100, 90), (30, 8))  # mouth: wide and flat
    ellipse(mask, (20, 40), (8, 30))  # ear: tall and narrow, same area
    lip = mask.astype(bool)
    m = m_filter(lip)
    py, px = np.unravel_index(np.argmax(m), m.shape)
    assert abs(px - 100) <= 31 and abs(py - 90) <= 9
    region = locate_mouth(lip, m)
    assert region.box == (70, 82, 130, 98)


def test_split_lips_are_linked_by_the_tracked_points():
    mask = np.zeros((80, 120), np.uint8)
    ellipse(mask, (60, 22), (20, 5))  # upper lip
    ellipse(mask, (60, 62), (20, 7))  # lower lip, far below: a wide open mouth
    lip = mask.astype(bool)
    m = m_filter(lip)
    alone = locate_mouth(lip, m)
    assert alone.box[3] - alone.box[1] < 16  # one lip only
    points = np.array([[60, 17], [60, 69], [40, 40], [80, 40]], float)
    linked = follow_mouth(lip, points, (38, 15, 82, 70))
    assert linked.box == (40, 17, 80, 69)


def test_on_first_sight_the_facing_lip_of_an_open_mouth_is_joined():
    mask = np.zeros((80, 120), np.uint8)
    ellipse(mask, (60, 30), (30, 5))
    ellipse(mask, (60, 50), (30, 7))
    lip = mask.astype(bool)
    assert locate_mouth(lip, m_filter(lip)).box == (30, 25, 90, 57)


def test_a_shadow_running_off_the_region_is_no_facing_lip():
    """Above an open mouth's lower lip, a larger reddish shadow that runs off the region's
    top (a nasolabial fold in shade) is passed over for the thin upper lip."""
    mask = np.zeros((80, 120), np.uint8)
    ellipse(mask, (60, 50), (30, 7))  # the lower lip, where M peaks
    ellipse(mask, (62, 34), (24, 3))  # the thin upper lip
    cv2.rectangle(mask, (25, 0), (55, 26), 1, -1)  # the shadow, from the top border down
    lip = mask.astype(bool)
    region = locate_mouth(lip, m_filter(lip))
    assert region.box == (30, 31, 90, 57)
    mask[:, :] = 0
    ellipse(mask, (60, 50), (30, 7))
    cv2.rectangle(mask, (25, 0), (55, 26), 1, -1)  # the shadow alone: the lower lip alone
    lip = mask.astype(bool)
    assert locate_mouth(lip, m_filter(lip)).box == (30, 43, 90, 57)


def test_no_lip_pixels_gives_none():
    lip = np.zeros((10, 10), bool)
    assert locate_mouth(lip, m_filter(lip)) is None
    assert follow_mouth(lip, np.array([[5.0, 5.0]]), (2, 2, 8, 8)) is None


def test_corners_extend_sideways_into_faded_lip_only():
    """The lip class stops short of the corners; lip-like pixels beside the box, in its
    rows and touching the mouth, are taken in. Lip-like skin above the mouth, a patch
    beside it that does not touch it and anything beyond the reach stay out."""
    from liptrack.analysis.lipbox import LipRegion, extend_corners

    lip = ellipse(np.zeros((60, 120), np.uint8), (60, 30), (24, 8)).astype(bool)
    ys, xs = np.nonzero(lip)
    region = LipRegion(box=(int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())), mask=lip, peak=None)
    x0, y0, x1, y1 = region.box
    like = np.zeros_like(lip)
    like[28:33, x1 + 1 : x1 + 8] = True  # faded right corner, touching the mouth
    like[28:32, x0 - 4 : x0 + 2] = True  # faded left corner, touching it
    like[y0 - 6 : y0 - 2, 50:70] = True  # philtrum above: outside the box's rows
    like[20:22, x0 - 8 : x0 - 6] = True  # a patch beside, not touching the mouth
    like[29:31, x1 + 8 : x1 + 40] = True  # a long streak: only the reach is taken
    grown = extend_corners(region, lambda window: like[window].copy(), reach=0.2)
    reach = int(np.ceil(0.2 * (x1 - x0 + 1)))
    assert grown.box[0] == x0 - 4 and grown.box[1:3] == (y0, min(x1 + reach, 119))
    assert grown.box[3] == y1
    assert not grown.mask[y0 - 6 : y0 - 2].any()  # the philtrum stayed out
    assert not grown.mask[20:22, x0 - 8 : x0 - 6].any()
    assert grown.mask[lip].all()  # nothing of the mouth is lost
    # Nothing lip-like beside the mouth: the region comes back unchanged.
    assert extend_corners(region, lambda window: np.zeros_like(lip)[window]) is region

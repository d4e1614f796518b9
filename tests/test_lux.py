import cv2
import numpy as np
import pytest

from liptrack.analysis.lux import CHAIN, PAPER, default_lambda, is_colour, lux, lux_luminance
from liptrack.io.footage import open_footage

HUE_BLUE_WEIGHT = CHAIN.blue_weight


def by_hand(r, g, b):
    """Eq. 1 and the first branch of Eq. 2 written out."""
    L = (r + 1) ** 0.3 * (g + 1) ** 0.6 * (b + 1) ** 0.1 - 1
    return L, 256 * (L + 1) / (r + 1)


def chain_hue(r, g, b, w=HUE_BLUE_WEIGHT):
    """The hue the chain uses by default: Eq. 2 with blue's exponent ``w`` (Eq. 2: 0.1), the
    rest of the 0.7 on green."""
    return 256 * ((g + 1) / (r + 1)) ** (0.7 - w) * ((b + 1) / (r + 1)) ** w


def pixel(r, g, b):
    return np.array([[[b, g, r]]], np.uint8)


@pytest.mark.parametrize("rgb", [(200, 150, 120), (180, 100, 100), (255, 200, 180), (120, 60, 50)])
def test_reddish_colours_match_the_equations(rgb):
    L_hand, U_hand = by_hand(*rgb)
    L, U, _ = lux(pixel(*rgb), dark_threshold=5, params=PAPER)
    assert L[0, 0] == pytest.approx(L_hand, rel=1e-5)
    assert U[0, 0] == pytest.approx(U_hand, rel=1e-5)
    L, U, _ = lux(pixel(*rgb), dark_threshold=5)
    assert L[0, 0] == pytest.approx(L_hand, rel=1e-5)
    assert U[0, 0] == pytest.approx(chain_hue(*rgb), rel=1e-5)


def test_lips_are_lower_in_hue_than_skin():
    for hue in (lambda *c: by_hand(*c)[1], chain_hue):
        assert hue(180, 100, 100) < hue(200, 150, 120) - 20


def test_bluish_lips_stand_out_from_warm_skin_with_blue_counted_for_the_lips():
    """Pale, purplish lips against warm skin (as on the tpsmm clip): blue counted as in
    Eq. 2 (for the skin) narrows the gap, blue left out widens it, and the chain's hue, which
    counts blue for the lips (LuxParams.blue_weight < 0), widens it most."""
    assert HUE_BLUE_WEIGHT < 0
    skin, lip = (205, 150, 125), (190, 130, 135)
    _, u_skin = by_hand(*skin)
    _, u_lip = by_hand(*lip)
    without_blue = chain_hue(*skin, w=0.0) - chain_hue(*lip, w=0.0)
    assert chain_hue(*skin) - chain_hue(*lip) > without_blue > u_skin - u_lip
    _, U, _ = lux(np.concatenate([pixel(*skin), pixel(*lip)], axis=1), dark_threshold=5)
    assert U[0, 0] - U[0, 1] == pytest.approx(chain_hue(*skin) - chain_hue(*lip), rel=1e-4)


@pytest.mark.parametrize("rgb", [(100, 150, 200), (128, 128, 128), (0, 255, 0), (250, 250, 250)])
def test_r_not_above_l_saturates(rgb):
    L, U, _ = lux(pixel(*rgb), dark_threshold=0)
    assert rgb[0] <= L[0, 0] + 1e-3
    assert U[0, 0] == 255.0


def test_dark_pixels_below_lambda_saturate():
    L_hand, U_hand = by_hand(30, 10, 10)
    assert L_hand == pytest.approx(14.0, abs=0.1)
    _, U, _ = lux(pixel(30, 10, 10), dark_threshold=20)
    assert U[0, 0] == 255.0
    _, U, _ = lux(pixel(30, 10, 10), dark_threshold=5)
    assert U[0, 0] == pytest.approx(U_hand, rel=1e-5)


def test_default_lambda_follows_the_luminance_and_is_bounded():
    bright = np.full((4, 4), 160.0, np.float32)
    assert default_lambda(bright) == pytest.approx(0.35 * 160)
    assert default_lambda(np.zeros((4, 4), np.float32)) == CHAIN.dark_min
    assert default_lambda(np.full((4, 4), 255.0, np.float32)) == CHAIN.dark_max
    _, _, lam = lux(np.full((8, 8, 3), 100, np.uint8))
    assert lam == pytest.approx(0.35 * 100, rel=1e-4)


def test_lambda_follows_the_local_light():
    """Side light: a dark-red lip in the shaded half is a lip, not a cavity; a black gap
    in the lit half is a cavity."""
    from liptrack.analysis.lux import local_lambda

    img = np.zeros((60, 120, 3), np.uint8)
    img[:, :60] = (20, 30, 70)  # shaded half: dim skin
    img[:, 60:] = (120, 150, 205)  # lit half
    img[25:35, 20:40] = (10, 12, 40)  # a lip in the shade (L about 24)
    img[25:35, 80:100] = (8, 8, 10)  # a dark gap in the light
    L, U, _ = lux(img)
    assert U[30, 30] < 255 and U[30, 90] == 255
    lam = local_lambda(L)
    assert lam[30, 10] < lam[30, 110]


def test_every_colour_agrees_with_a_direct_computation():
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)
    b, g, r = (img[..., i].astype(np.float64) for i in range(3))
    L_ref = (r + 1) ** 0.3 * (g + 1) ** 0.6 * (b + 1) ** 0.1 - 1
    U_ref = np.where((r > L_ref) & (L_ref >= 30), np.minimum(255, 256 * (L_ref + 1) / (r + 1)), 255)
    L, U, _ = lux(img, dark_threshold=30, params=PAPER)
    np.testing.assert_allclose(lux_luminance(img), L_ref, rtol=1e-4, atol=1e-3)
    # Pixels within float error of a branch boundary may fall either way.
    clear = (np.abs(r - L_ref) > 1e-2) & (np.abs(L_ref - 30) > 1e-2)
    np.testing.assert_allclose(U[clear], U_ref[clear], rtol=1e-4, atol=1e-3)


def test_rejects_non_colour_input():
    with pytest.raises(ValueError, match="BGR uint8"):
        lux(np.zeros((4, 4), np.uint8))


def test_a_pale_colour_picture_between_black_bars_is_colour(carphone):
    """The carphone frame with most of its colour taken out (a pale, dim scene) is still
    colour, and stays so letterboxed in black bars eight times its area (near-black and
    near-white pixels show no colour either way); grey footage in the same bars, and a black
    frame, are not."""
    image = next(iter(open_footage(carphone))).image
    grey = cv2.cvtColor(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    pale = cv2.addWeighted(image, 0.35, grey, 0.65, 0)
    h, w = image.shape[:2]

    def letterboxed(picture):
        canvas = np.zeros((3 * h, 3 * w, 3), np.uint8)
        canvas[h : 2 * h, w : 2 * w] = picture
        return canvas

    assert is_colour(pale) and is_colour(letterboxed(pale))
    assert not is_colour(letterboxed(grey))
    assert not is_colour(np.zeros_like(image))

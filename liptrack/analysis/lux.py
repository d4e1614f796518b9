"""LUX colour space: luminance L (Eq. 1) and the simplified hue U (Eq. 2).

    L = (R+1)^0.3 (G+1)^0.6 (B+1)^0.1 - 1                       (Eq. 1)
    U = 256 (L+1)/(R+1)   if R > L and L >= lambda               (Eq. 2)
        255               otherwise

Written out, the hue of Eq. 2 is 256 ((G+1)/(R+1))^0.6 ((B+1)/(R+1))^0.1: green and
blue against red. The chain uses it with blue counted the other way, for the lips,
256 ((G+1)/(R+1))^1.0 ((B+1)/(R+1))^-0.3 (see HUE_BLUE_WEIGHT); L and the branches are
Eq. 1 and 2's.

U is low on lips (red chromaticity), higher on skin, and saturated at 255 on
non-reddish pixels (background, teeth) and on very dark ones (mouth cavity,
nostrils). This runs on every pixel of every frame, so both come from one lookup
table: log(L+1) and log(U/256) are weighted sums of log(B+1), log(G+1), log(R+1).
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

# log(c+1) of every channel level (float32: the precision the rest of the chain uses).
_LOG1P = np.log1p(np.arange(256, dtype=np.float64)).astype(np.float32)

#: Blue's exponent in the hue, 256 ((G+1)/(R+1))^(0.7 - w) ((B+1)/(R+1))^w. Eq. 2 has
#: w = 0.1 (PAPER_BLUE_WEIGHT): a bluer pixel looks more like skin. Lips are bluer against red
#: than the skin around them (pale and purplish lips most), so blue is counted for the lips
#: (measured on the dev photos and clips: TUNING.md).
HUE_BLUE_WEIGHT = -0.3
PAPER_BLUE_WEIGHT = 0.1


@lru_cache(maxsize=8)
def _log_weights(blue_weight: float) -> np.ndarray:
    """(2, 3) weights of log(B+1), log(G+1), log(R+1) in log(L+1) (Eq. 1) and log(U/256)."""
    return np.array([[0.1, 0.6, 0.3], [blue_weight, 0.7 - blue_weight, -0.7]], np.float32)


def _logs(bgr: np.ndarray, blue_weight: float) -> np.ndarray:
    """log(L+1) and log(U/256) before Eq. 2's branches, (H, W, 2) float32: one table
    look-up of the three channels and one weighted sum per output (OpenCV, on the whole
    image at once)."""
    return cv2.transform(cv2.LUT(bgr, _LOG1P), _log_weights(blue_weight))


#: Fraction of the local mean luminance below which a pixel counts as "very dark"
#: (lambda = LAMBDA_FRACTION * mean L around it). The paper gives no value; 0.35 puts
#: the threshold well under skin and lips in shade (which stay above half the mean)
#: and above the mouth cavity and nostrils (under a quarter). The mean is taken over
#: a neighbourhood a sixth of the region wide (LAMBDA_SPAN) rather than the whole
#: region, so that under side light the shaded half of the lips is not taken for a
#: cavity (measured: TUNING.md).
LAMBDA_FRACTION = 0.35
#: Bounds on lambda, in luminance levels, so that a very dark or very bright
#: frame still gets a usable threshold.
LAMBDA_MIN, LAMBDA_MAX = 8.0, 80.0
#: Width of the neighbourhood of the local mean, as a fraction of the region's width.
LAMBDA_SPAN = 1.0 / 6.0


def lux_luminance(bgr: np.ndarray) -> np.ndarray:
    """L of Eq. 1 for a BGR uint8 image (H, W, 3); float32 (H, W) in 0..255."""
    return cv2.exp(_logs(bgr, HUE_BLUE_WEIGHT))[..., 0] - 1.0


def default_lambda(luminance: np.ndarray) -> float:
    """Dark threshold lambda from the region's luminance statistics (see LAMBDA_FRACTION)."""
    return float(np.clip(LAMBDA_FRACTION * float(luminance.mean()), LAMBDA_MIN, LAMBDA_MAX))


def local_lambda(luminance: np.ndarray) -> np.ndarray:
    """Dark threshold lambda per pixel: LAMBDA_FRACTION of the local mean luminance, bounded."""
    h, w = luminance.shape
    sigma = max(2.0, LAMBDA_SPAN * w)
    # The mean is smooth on the scale of sigma: blurred at a quarter of the resolution
    # and interpolated back it is the same to a fraction of a level, for a sixteenth of
    # the cost of the full-size blur (the costliest step of LUX otherwise).
    step = int(min(4, sigma // 2, h // 4, w // 4)) or 1
    if step > 1:
        small = cv2.resize(luminance, (max(1, w // step), max(1, h // step)), interpolation=cv2.INTER_AREA)
        small = cv2.GaussianBlur(small, (0, 0), sigma / step, borderType=cv2.BORDER_REPLICATE)
        local = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    else:
        local = cv2.GaussianBlur(luminance, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
    return np.clip(LAMBDA_FRACTION * local, LAMBDA_MIN, LAMBDA_MAX)


def lux(
    bgr: np.ndarray, dark_threshold: float | None = None, blue_weight: float = HUE_BLUE_WEIGHT
) -> tuple[np.ndarray, np.ndarray, float]:
    """L (Eq. 1) and U (Eq. 2) of a BGR uint8 image.

    Returns ``(L, U, lambda)``: two float32 (H, W) maps and the dark threshold used:
    ``dark_threshold`` when given, else :func:`local_lambda` (its mean is returned).
    ``blue_weight``: blue's exponent in the hue (HUE_BLUE_WEIGHT; PAPER_BLUE_WEIGHT
    gives Eq. 2 exactly).
    """
    if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
        raise ValueError(f"lux needs a BGR uint8 image (H, W, 3), got {bgr.dtype} {bgr.shape}")
    exps = cv2.exp(_logs(bgr, float(blue_weight)))
    luminance = exps[..., 0] - 1.0
    hue = exps[..., 1] * 256.0
    lam = local_lambda(luminance) if dark_threshold is None else float(dark_threshold)
    hue[(bgr[..., 2] <= luminance) | (luminance < lam)] = 255.0
    np.minimum(hue, 255.0, out=hue)
    return luminance, hue, (cv2.mean(lam)[0] if isinstance(lam, np.ndarray) else lam)


def is_colour(bgr: np.ndarray) -> bool:
    """False for greyscale content stored as BGR (all three channels about equal).

    Compression leaves several levels of chroma error on grey footage (5 on an
    MPEG-4 grey frame), so the test is
    statistical: a colour face differs between R, G and B by tens of levels.
    """
    step = max(1, min(bgr.shape[:2]) // 96)
    small = bgr[::step, ::step].astype(np.int16)
    spread = np.abs(small[..., 2] - small[..., 1]) + np.abs(small[..., 1] - small[..., 0])
    return float(spread.mean()) >= 10.0 or float(np.percentile(spread, 99)) >= 24.0

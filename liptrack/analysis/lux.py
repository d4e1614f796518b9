"""LUX colour space: luminance L (Eq. 1) and the simplified hue U (Eq. 2).

    L = (R+1)^0.3 (G+1)^0.6 (B+1)^0.1 - 1                       (Eq. 1)
    U = 256 (L+1)/(R+1)   if R > L and L >= lambda               (Eq. 2)
        255               otherwise

Written out, the hue of Eq. 2 is 256 ((G+1)/(R+1))^0.6 ((B+1)/(R+1))^0.1: green and
blue against red. The chain uses it with blue counted the other way, for the lips,
256 ((G+1)/(R+1))^1.0 ((B+1)/(R+1))^-0.3 (LuxParams.blue_weight); L and the branches are
Eq. 1 and 2's.

U is low on lips (red chromaticity), higher on skin, and saturated at 255 on
non-reddish pixels (background, teeth) and on very dark ones (mouth cavity,
nostrils). This runs on every pixel of every frame, so both come from one lookup
table: log(L+1) and log(U/256) are weighted sums of log(B+1), log(G+1), log(R+1).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

# log(c+1) of every channel level (float32: the precision the rest of the chain uses).
_LOG1P = np.log1p(np.arange(256, dtype=np.float64)).astype(np.float32)

#: Blue's exponent in Eq. 2's hue as the paper writes it: a bluer pixel looks more like skin.
PAPER_BLUE_WEIGHT = 0.1


@dataclass(frozen=True)
class LuxParams:
    """The chain's LUX: the hue's blue weight and the dark threshold lambda of Eq. 2. The
    tracker and the loop's evidence and re-segmentation read the same instance (with the
    frame result's HueSpace), so a lip class means the same hue in all three."""

    #: Blue's exponent w in the hue, 256 ((G+1)/(R+1))^(0.7 - w) ((B+1)/(R+1))^w. Eq. 2 has
    #: w = 0.1 (PAPER_BLUE_WEIGHT); lips are bluer against red than the skin around them (pale
    #: and purplish lips most), so blue is counted for the lips (TUNING.md).
    blue_weight: float = -0.3
    #: lambda of Eq. 2 in luminance levels; None derives it per pixel (local_lambda).
    dark_threshold: float | None = None
    #: "Very dark" is under this fraction of the local mean luminance (the paper gives no
    #: value): under skin and lips in shade (above half the mean), above the mouth cavity and
    #: nostrils (under a quarter) (TUNING.md).
    dark_fraction: float = 0.35
    #: Bounds on lambda (luminance levels), so that a very dark or very bright frame still
    #: gets a usable threshold.
    dark_min: float = 8.0
    dark_max: float = 80.0
    #: The local mean's neighbourhood, a fraction of the region's width: a sixth, not the whole
    #: region, so that under side light the shaded half of the lips is not taken for a cavity.
    dark_span: float = 1.0 / 6.0


@lru_cache(maxsize=8)
def _log_weights(blue_weight: float) -> np.ndarray:
    """(2, 3) weights of log(B+1), log(G+1), log(R+1) in log(L+1) (Eq. 1) and log(U/256)."""
    return np.array([[0.1, 0.6, 0.3], [blue_weight, 0.7 - blue_weight, -0.7]], np.float32)


def _logs(bgr: np.ndarray, blue_weight: float) -> np.ndarray:
    """log(L+1) and log(U/256) before Eq. 2's branches, (H, W, 2) float32: one table
    look-up of the three channels and one weighted sum per output (OpenCV, on the whole
    image at once)."""
    return cv2.transform(cv2.LUT(bgr, _LOG1P), _log_weights(blue_weight))


#: The chain's LUX as tuned (TUNING.md).
CHAIN = LuxParams()
#: Eq. 1 and 2 exactly as the paper writes them (with the chain's lambda).
PAPER = LuxParams(blue_weight=PAPER_BLUE_WEIGHT)


def lux_luminance(bgr: np.ndarray) -> np.ndarray:
    """L of Eq. 1 for a BGR uint8 image (H, W, 3); float32 (H, W) in 0..255."""
    return cv2.exp(_logs(bgr, CHAIN.blue_weight))[..., 0] - 1.0


def default_lambda(luminance: np.ndarray, params: LuxParams = CHAIN) -> float:
    """Dark threshold lambda from the region's luminance statistics (LuxParams.dark_fraction)."""
    p = params
    return float(np.clip(p.dark_fraction * float(luminance.mean()), p.dark_min, p.dark_max))


def local_lambda(luminance: np.ndarray, params: LuxParams = CHAIN) -> np.ndarray:
    """Dark threshold lambda per pixel: dark_fraction of the local mean luminance, bounded."""
    p = params
    h, w = luminance.shape
    sigma = max(2.0, p.dark_span * w)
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
    return np.clip(p.dark_fraction * local, p.dark_min, p.dark_max)


def lux(
    bgr: np.ndarray, dark_threshold: float | None = None, params: LuxParams = CHAIN
) -> tuple[np.ndarray, np.ndarray, float]:
    """L (Eq. 1) and U (Eq. 2) of a BGR uint8 image.

    Returns ``(L, U, lambda)``: two float32 (H, W) maps and the dark threshold used:
    ``dark_threshold`` when given, else ``params.dark_threshold``, else :func:`local_lambda`
    (its mean is returned). ``params``: the chain's (CHAIN) or the paper's (PAPER) LUX.
    """
    if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
        raise ValueError(f"lux needs a BGR uint8 image (H, W, 3), got {bgr.dtype} {bgr.shape}")
    exps = cv2.exp(_logs(bgr, float(params.blue_weight)))
    luminance = exps[..., 0] - 1.0
    hue = exps[..., 1] * 256.0
    if dark_threshold is None:
        dark_threshold = params.dark_threshold
    lam = local_lambda(luminance, params) if dark_threshold is None else float(dark_threshold)
    hue[(bgr[..., 2] <= luminance) | (luminance < lam)] = 255.0
    np.minimum(hue, 255.0, out=hue)
    return luminance, hue, (cv2.mean(lam)[0] if isinstance(lam, np.ndarray) else lam)


def balanced(image: np.ndarray, gains: np.ndarray | None) -> np.ndarray:
    """``image`` (BGR uint8) with its channels scaled by ``gains`` (face.skin_balance;
    saturated at 255), or itself without gains."""
    return image if gains is None else cv2.transform(image, np.diag(gains))


@dataclass(frozen=True, eq=False)
class HueSpace:
    """The LUX one face is seen in: the chain's parameters after the face's own channel gains
    (face.skin_balance, for a face whose skin is not reddish; None: the frame as it is). The
    tracker hands it on with each frame result, so the loop sees the hue the tracker saw."""

    params: LuxParams = CHAIN
    balance: np.ndarray | None = None

    def lux(
        self, bgr: np.ndarray, dark_threshold: float | None = None
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """:func:`lux` of ``bgr`` balanced by this face's gains."""
        return lux(balanced(bgr, self.balance), dark_threshold, self.params)


def is_colour(bgr: np.ndarray) -> bool:
    """False for greyscale content stored as BGR (all three channels about equal).

    Compression leaves several levels of chroma error on grey footage (5 on an
    MPEG-4 grey frame), so the test is
    statistical: a colour face differs between R, G and B by tens of levels. Pixels near
    black or white show no colour either way and are left out: black bars or a turned
    picture's corners took a pale colour photo under the bar (a dev photo turned by 15
    degrees: mean spread 15.2 -> 9.9 with its black corners, 15.2 without them).
    """
    step = max(1, min(bgr.shape[:2]) // 96)
    small = bgr[::step, ::step].astype(np.int16)
    level = small.sum(axis=2)
    small = small[(level > 3 * 16) & (level < 3 * 240)]
    if small.size == 0:  # black, white or both: no colour to see
        return False
    spread = np.abs(small[:, 2] - small[:, 1]) + np.abs(small[:, 1] - small[:, 0])
    return float(spread.mean()) >= 10.0 or float(np.percentile(spread, 99)) >= 24.0

"""3-class k-means on hue features: lips, face, background (section 2.1).

Two features per pixel: the mean of U in a square neighbourhood, and the largest
deviation of U from that mean inside the neighbourhood. Centres are initialised
from the hue histogram (the mode of U is the mean face hue: the face covers most
of the analysed region), re-estimated on every frame so the classes follow
lighting changes, and warm-started from the previous frame's centres. The
background centre is pinned at U = 255 (see _lloyd).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import AnalysisError
from .kernels import kernel

LIPS, FACE, BACKGROUND = 0, 1, 2
CLASS_NAMES = ("lips", "face", "background")


@dataclass(frozen=True)
class KMeansParams:
    #: Side of the square neighbourhood, in working pixels (odd).
    neighbourhood: int = 5
    #: Weight of the deviation feature against the mean feature in the distance.
    deviation_weight: float = 0.5
    #: Initial lip centre below the face hue, as a fraction of (255 - face hue) and
    #: at least `min_lip_offset` hue levels: lips are redder, so lower in U.
    lip_offset_fraction: float = 0.5
    min_lip_offset: float = 8.0
    #: Lloyd iterations per frame: warm-started from the previous frame, the centres keep
    #: converging over frames (measured: TUNING.md).
    iterations: int = 3
    #: ... stopping sooner once no centre moves by more than this (hue levels; the lip and
    #: face centres lie tens of levels apart, and warm-started they have mostly settled).
    tolerance: float = 1.0
    #: Where the lip/face decision boundary sits between the two centres (0 = at the
    #: lip centre, 0.5 = plain nearest centre). The lip class is a few percent of the
    #: pixels, so the midpoint takes in the darker tail of the much larger skin class;
    #: moving the boundary toward the lip centre is the Bayes decision with those
    #: class sizes as priors. 0.3 was measured best on the dev clips (precision 0.8-0.9
    #: against the reference mouth polygon, recall about 0.9).
    lip_boundary: float = 0.3
    #: A warm start is abandoned (centres re-initialised from the histogram) when it
    #: ends with more than this fraction of lip pixels: the classes have drifted.
    max_lip_fraction: float = 0.35
    #: Face pixels that still lean toward the lips: mean U below this fraction of the way
    #: from the lip centre to the face centre (0.5 would be the plain nearest centre).
    #: The lip box takes them in beside the lip corners, where lip hue fades (lipbox.
    #: extend_corners).
    lip_like_boundary: float = 0.6
    #: This face's own samples at first sight (mouth coordinates, face.MouthPrior: u along the
    #: mouth, v across it, in detected corners' distances): the lips between the detected
    #: corners (|u| at most, v from, v to), the cheeks beside them (|u| from, to, v from, to).
    lip_sample: tuple[float, float, float] = (0.25, -0.05, 0.35)
    skin_sample: tuple[float, float, float, float] = (0.65, 0.95, -0.25, 0.3)
    #: The lip sample also holds skin where a detected corner is off, and the opening: its lower
    #: quartile of mean U is the lips' (the reddest, lowest U); the skin's is the median.
    lip_quantile: float = 25.0
    #: Features are quantised (the mean of U to ``mean_step`` levels, the deviation to
    #: ``dev_step``, up to 128); k-means then runs on the occupied bins of the 2-D histogram (a
    #: few hundred, weighted by their counts) instead of on every pixel, with the same result
    #: up to that quantisation. The lip and face centres lie tens of levels apart; measured,
    #: steps of 1 and 4 instead of 1 and 1 change no dev or synthetic figure by more than 0.1 %
    #: of the mouth width and take a quarter off the classification.
    mean_step: int = 1
    dev_step: int = 4

    @property
    def dev_bins(self) -> int:
        """The histogram's deviation bins (deviations up to 128, ``dev_step`` levels each)."""
        return 128 // self.dev_step


def hue_mean(hue: np.ndarray, neighbourhood: int = 5) -> np.ndarray:
    """Neighbourhood mean of U (float32), the first k-means feature."""
    k = int(neighbourhood) | 1
    return cv2.blur(hue, (k, k), borderType=cv2.BORDER_REPLICATE)


def lip_like(
    hue: np.ndarray,
    classes: np.ndarray,
    centres: np.ndarray,
    params: KMeansParams,
    window: tuple[slice, slice] = (slice(None), slice(None)),
) -> np.ndarray:
    """Boolean map, over ``window`` (rows, columns) of the image, of the face-class pixels
    whose mean U is within ``lip_like_boundary`` of the way from the lip centre to the
    face centre: faded lip, not clearly skin."""
    lips, face = float(centres[LIPS, 0]), float(centres[FACE, 0])
    limit = lips + params.lip_like_boundary * (face - lips)
    rows, cols = (range(*s.indices(n)) for s, n in zip(window, hue.shape, strict=True))
    # The neighbourhood mean over the window and a margin of half a neighbourhood: the
    # same values as over the whole image.
    r = (int(params.neighbourhood) | 1) // 2
    y0, x0 = max(0, rows.start - r), max(0, cols.start - r)
    mean = hue_mean(hue[y0 : rows.stop + r, x0 : cols.stop + r], params.neighbourhood)
    inner = mean[rows.start - y0 : rows.stop - y0, cols.start - x0 : cols.stop - x0]
    return (classes[window] == FACE) & (inner < limit)


def hue_features(hue: np.ndarray, neighbourhood: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Neighbourhood mean of U and the largest |U - mean| in the neighbourhood (float32 maps)."""
    k = int(neighbourhood) | 1
    mean = hue_mean(hue, k)
    kernel = np.ones((k, k), np.uint8)
    high = cv2.dilate(hue, kernel, borderType=cv2.BORDER_REPLICATE) - mean
    low = mean - cv2.erode(hue, kernel, borderType=cv2.BORDER_REPLICATE)
    return mean, np.maximum(high, low)


def face_hue(hue: np.ndarray) -> float:
    """Mean face hue: the mode of the U histogram over non-saturated pixels (smoothed)."""
    values = hue[hue < 254.5]
    if values.size < 16:
        return 200.0
    hist = np.bincount(values.astype(np.int32).ravel(), minlength=256).astype(np.float32)
    hist = np.convolve(hist, np.ones(7, np.float32) / 7.0, mode="same")
    # The face is most of the region, so its hue is the largest peak; refine to the
    # mean of the values near the peak so the centre is not quantised.
    peak = int(np.argmax(hist))
    near = values[np.abs(values - peak) <= 6]
    return float(near.mean()) if near.size else float(peak)


def face_centres(hue: np.ndarray, grid, params: KMeansParams = KMeansParams()) -> np.ndarray:
    """(3, 2) initial centres from this face's own pixels: the lip centre from the pixels
    between the detected mouth corners, the face centre from the cheeks beside them (``grid``:
    the mouth coordinates (u, v) of every pixel), so that pale lips, dark skin, lipstick and a
    colour cast start from what this face looks like. The histogram's (initial_centres) when
    either sample is too small (a region cut by the frame's edge)."""
    if grid is None:
        return initial_centres(hue, params)
    u, v = grid
    au = np.abs(u)
    mean = hue_mean(hue, params.neighbourhood)
    usable = hue < 254.5  # Eq. 2's saturated pixels (teeth, the cavity, background) are no sample
    lip_u, lip_v0, lip_v1 = params.lip_sample
    lips = mean[usable & (au <= lip_u) & (v >= lip_v0) & (v <= lip_v1)]
    s_u0, s_u1, s_v0, s_v1 = params.skin_sample
    skin = mean[usable & (au >= s_u0) & (au <= s_u1) & (v >= s_v0) & (v <= s_v1)]
    if lips.size < 16 or skin.size < 16:
        return initial_centres(hue, params)
    face = float(np.median(skin))
    lip = min(float(np.percentile(lips, params.lip_quantile)), face - params.min_lip_offset)
    return np.array([[lip, 4.0], [face, 2.0], [255.0, 0.0]], np.float32)


def initial_centres(hue: np.ndarray, params: KMeansParams = KMeansParams()) -> np.ndarray:
    """(3, 2) centres (mean U, deviation) for lips, face and background from the histogram."""
    face = face_hue(hue)
    lip = face - max(params.min_lip_offset, params.lip_offset_fraction * (255.0 - face))
    return np.array([[lip, 4.0], [face, 2.0], [255.0, 0.0]], np.float32)


def _histogram(mean, deviation, params: KMeansParams):
    """Each pixel's bin in the 2-D histogram of the features, and the bins' counts. Both
    features lie in 0..255 (the deviation is capped at the last bin); the bins start at the
    lowest mean present (``low``), so the histogram spans only the hues there are. (In single
    precision, as the features are; the casts truncate, as C's do.)"""
    # U lies in 0..255 (Eq. 2); anything else (NaN) would index outside the counts.
    if not ((mean >= 0.0) & (mean <= 255.0) & (deviation >= 0.0)).all():
        raise AnalysisError("hue features outside 0..255")
    dev_bins = params.dev_bins
    levels = (mean * np.float32(1.0 / params.mean_step) + np.float32(0.5)).astype(np.int32)
    low = int(levels.min())
    deviation_bin = np.minimum(
        deviation * np.float32(1.0 / params.dev_step) + np.float32(0.5), np.float32(dev_bins - 1)
    )
    keys = (levels - np.int32(low)) * np.int32(dev_bins) + deviation_bin.astype(np.int32)
    return keys, low, np.bincount(keys.ravel())


def classify(
    hue: np.ndarray,
    centres: np.ndarray | None = None,
    params: KMeansParams = KMeansParams(),
    sample: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Class map (uint8 H x W: LIPS, FACE, BACKGROUND) and the re-estimated (3, 2) centres.

    ``centres`` warm-starts the iterations (the previous frame's); None initialises
    from the hue histogram. ``sample`` (bool H x W): only these pixels move the centres (the
    face's own, not a red wall or collar beside it, which would draw the lip centre away from
    the lips); every pixel is classified.
    """
    mean, deviation = hue_features(hue, params.neighbourhood)
    keys, low, counts = _histogram(mean, deviation, params)
    bins = (counts > 0).nonzero()[0]
    sampled = counts if sample is None else np.bincount(keys[sample], minlength=counts.size)
    total = hue.size if sample is None else max(1, int(np.count_nonzero(sample)))
    weight = sampled[bins].astype(np.float64)
    dev_bins = params.dev_bins
    features = (
        (bins // dev_bins + low) * float(params.mean_step),
        (bins % dev_bins) * float(params.dev_step),
        weight,
    )
    table = np.empty(counts.size, np.uint8)  # bin -> class, read by every pixel
    if centres is not None:
        bin_labels, new = _lloyd(features, np.array(centres, np.float32), params)
        if weight[bin_labels == LIPS].sum() <= params.max_lip_fraction * total:
            table[bins] = bin_labels
            return table[keys], new
    bin_labels, new = _lloyd(features, initial_centres(hue, params), params)
    table[bins] = bin_labels
    return table[keys], new


@kernel("f8[:], f8[:], f8[:], f8[:, :], f8[:], i8, f8")
def lloyd_steps(m, d, weight, c, unscale, iterations, tolerance):
    """Weighted Lloyd iterations from centres ``c`` (3, 2, in the scaled feature space) over
    bins with features (m, d) and counts ``weight``; the background centre stays at (255, 0).
    Returns the bins' labels (nearest centre, the first of equals) and the centres."""
    labels = np.zeros(m.size, np.intp)
    c = c.copy()
    for _ in range(iterations):
        sums = np.zeros((3, 3))  # per class: weight, weighted sums of m and d
        for b in range(m.size):
            best, label = np.inf, 0
            for k in range(3):
                # |x - c|^2 less |x|^2, the same for every class
                distance = c[k, 0] * c[k, 0] + c[k, 1] * c[k, 1] - 2.0 * (m[b] * c[k, 0] + d[b] * c[k, 1])
                if distance < best:
                    best, label = distance, k
            labels[b] = label
            sums[label, 0] += weight[b]
            sums[label, 1] += weight[b] * m[b]
            sums[label, 2] += weight[b] * d[b]
        moved = 0.0
        for k in range(3):
            if k == BACKGROUND:
                new0, new1 = 255.0, 0.0
            elif sums[k, 0] > 0:
                new0, new1 = sums[k, 1] / sums[k, 0], sums[k, 2] / sums[k, 0]
            else:
                new0, new1 = c[k, 0], c[k, 1]
            moved = max(moved, abs(new0 - c[k, 0]) * unscale[0], abs(new1 - c[k, 1]) * unscale[1])
            c[k, 0], c[k, 1] = new0, new1
        if moved < tolerance:
            break
    return labels, c


def _lloyd(features, centres: np.ndarray, params: KMeansParams):
    """Weighted Lloyd iterations over histogram bins from ``centres``.

    Returns the bins' labels in semantic order and the final centres.
    """
    m, d_raw, weight = features
    m = m.astype(np.float64)
    w = float(params.deviation_weight)
    # The deviation scaled by its weight: plain squared distances in that space. The
    # background centre stays at the saturated hue: every non-reddish or very dark pixel
    # has U = 255 exactly (Eq. 2), so that class is known a priori. A free centre would,
    # in a tight region with no real background, split the skin or the lips into two
    # classes instead.
    unscale = np.array([1.0, 1.0 / w])
    c = centres.astype(np.float64) * (1.0, w)
    labels, c = lloyd_steps(m, d_raw * w, weight, c, unscale, params.iterations, params.tolerance)
    centres = c * unscale
    # Keep the semantic order: lips have the lowest hue, background the highest.
    order = np.argsort(centres[:, 0], kind="stable")
    remap = np.empty(3, np.uint8)
    remap[order] = np.arange(3, dtype=np.uint8)
    centres = centres[order]
    labels = remap[labels]
    boundary = centres[LIPS, 0] + params.lip_boundary * (centres[FACE, 0] - centres[LIPS, 0])
    labels[(labels == LIPS) & (m >= boundary)] = FACE
    return labels, centres.astype(np.float32)

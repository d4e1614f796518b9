"""The mouth's mirror axis: where along the corners' line the mouth's picture is most like its
mirror image, a second view of the lips' middle beside the nose's parallax (tracker.middle_shift).

A mouth is nearly symmetric about its middle (the philtrum, the cupid's bow, the lower lip's
lowest point), so its luminance beside the corners' line matches its mirror image best about
that middle, wherever the corners were found: a corner found too far out moves the corners'
midpoint, not the axis. Shadows, a beard or a lopsided smile make a picture that mirrors no
axis well; the score (a correlation) says how well the best one does."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from .corners import mouth_axes


@dataclass(frozen=True)
class MirrorParams:
    """How the mirror axis is looked for, in shares of the mouth's width (TUNING.md)."""

    #: Samples per mouth width: the working scale's (a mouth is 40-60 working pixels wide).
    samples: int = 40
    #: The band compared, each side of the corners' line (the lips and a little beyond) ...
    band: float = 0.5
    #: ... from the axis out to this far each side (the corners at about 0.5) ...
    reach: float = 0.5
    #: ... for axes this far from the corners' midpoint, at most.
    max_shift: float = 0.15


@lru_cache(maxsize=8)
def _pairs(samples: int, reach: float, max_shift: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """For each candidate axis (a column offset from the patch's middle), the columns left and
    right of it compared, and the patch's width: (shifts, left (S, T), right (S, T), width)."""
    limit = round(max_shift * samples)
    shifts = np.arange(-limit, limit + 1)
    # The columns next to the axis are left out: a smooth picture matches there about any axis.
    t = np.arange(3, round(reach * samples) + 1)
    half = limit + int(t[-1])
    return shifts, half + shifts[:, None] - t, half + shifts[:, None] + t, 2 * half + 1


def mirror_axis(
    luminance: np.ndarray, left, right, params: MirrorParams = MirrorParams()
) -> tuple[float, float] | None:
    """The mirror axis of the mouth between corners ``left`` and ``right`` (x, y in the pixels
    of ``luminance``, a float32 picture): its offset from the corners' midpoint along their
    line, a share of their distance (+ toward ``right``), and its score (the correlation of
    the two sides, -1..1); None for corners too close to tell."""
    p = params
    left, right = np.asarray(left, float), np.asarray(right, float)
    width, along, across = mouth_axes({"corner_left": left, "corner_right": right})
    if not np.isfinite(width) or width < 8.0:
        return None
    shifts, a_cols, b_cols, columns = _pairs(p.samples, p.reach, p.max_shift)
    # The patch: the mouth resampled along and across the corners' line, samples per width.
    rows = round(p.band * p.samples)
    step = width / p.samples
    origin = 0.5 * (left + right) - (columns // 2) * step * along - rows * step * across
    to_frame = np.array(
        [
            [step * along[0], step * across[0], origin[0]],
            [step * along[1], step * across[1], origin[1]],
        ]
    )
    patch = cv2.warpAffine(
        luminance,
        to_frame,
        (columns, 2 * rows + 1),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )
    # Each candidate axis: the columns left of it against those right of it, mirrored; the
    # correlation from the columns' sums and their products (one Gram matrix), in doubles as
    # the means are taken out of the sums.
    patch = patch.astype(np.float64)
    sums, gram = patch.sum(axis=0), patch.T @ patch
    squares = np.diagonal(gram)
    n = patch.shape[0] * a_cols.shape[1]
    sum_a, sum_b = sums[a_cols].sum(axis=1), sums[b_cols].sum(axis=1)
    var_a = squares[a_cols].sum(axis=1) - sum_a * sum_a / n
    var_b = squares[b_cols].sum(axis=1) - sum_b * sum_b / n
    cov = gram.ravel()[a_cols * columns + b_cols].sum(axis=1) - sum_a * sum_b / n
    score = cov / np.sqrt(np.maximum(var_a * var_b, 0.0) + 1e-9)
    k = int(np.argmax(score))
    offset = float(shifts[k])
    if 0 < k < len(score) - 1:  # the peak between samples: a parabola through three
        curvature = score[k - 1] - 2.0 * score[k] + score[k + 1]
        if curvature < 0:
            offset += 0.5 * float(score[k - 1] - score[k + 1]) / float(curvature)
    return offset / p.samples, float(score[k])

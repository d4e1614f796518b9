"""Lip bounding box: the causal non-linear filter M (Eq. 3) and the lip component.

    M(i) = 1 + sum_{j in nu(i)} a_j M(j)   if i is a lip pixel
           0                               otherwise                   (Eq. 3)

nu(i) is the causal, connected neighbourhood of i in a raster scan: left, upper
left, up, upper right. A large left coefficient and small upper ones make M grow
along horizontal runs and saturate quickly across rows, so the biggest
horizontally elongated reddish shape (the mouth) gets the highest value, above
the ears and other blobs. The box is that of the connected lip component through
the maximum of M, joined with the components near the Lucas-Kanade points when
the two lips have split into two regions (an open [a]).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from .kernels import kernel


@dataclass(frozen=True)
class MFilterParams:
    """The M filter (Eq. 3) and the lip box it finds."""

    #: Coefficients a_j of Eq. 3: left, upper left, up, upper right.
    left: float = 0.95
    upper_left: float = 0.01
    up: float = 0.02
    upper_right: float = 0.01
    #: A lip component joins the mouth found when this share of its pixels lies in the mouth's
    #: zone (where the face's landmarks have the lips) and it holds this share of the mouth's
    #: pixels (a smile's lips split by the teeth, a lip broken by a highlight).
    zone_share: float = 0.8
    zone_min_area: float = 0.1
    #: How far beside the lip box the corners may extend into lip-like pixels, as a fraction
    #: of the box's width (see extend_corners).
    corner_reach: float = 0.2


def m_filter(lip: np.ndarray, params: MFilterParams = MFilterParams()) -> np.ndarray:
    """M of Eq. 3 for a boolean lip mask (H, W); float32 (H, W). Row by row in raster order,
    as the paper writes it (compiled: the recurrence runs pixel by pixel)."""
    lip = np.ascontiguousarray(lip, bool)
    p = params
    return m_filter_loop(lip, p.left, p.upper_left, p.up, p.upper_right).astype(np.float32)


@kernel("b1[:, :], f8, f8, f8, f8")
def m_filter_loop(lip, left, upper_left, up, upper_right):
    """Eq. 3's recursion over a boolean lip map, row by row (the loop m_filter runs; compiled)."""
    h, w = lip.shape
    m = np.zeros((h + 1, w + 2))  # a row above and a column each side, all zero
    for r in range(h):
        for x in range(w):
            if lip[r, x]:
                m[r + 1, x + 1] = (
                    1.0
                    + left * m[r + 1, x]
                    + upper_left * m[r, x]
                    + up * m[r, x + 1]
                    + upper_right * m[r, x + 2]
                )
    return m[1:, 1:-1]


@dataclass
class LipRegion:
    """The mouth as found in the lip map: box (x0, y0, x1, y1 inclusive) and its mask."""

    box: tuple[int, int, int, int]
    mask: np.ndarray  # bool (H, W): the lip pixels of the mouth component(s)
    peak: tuple[int, int] | None  # (x, y) of the maximum of M (initial localisation only)

    def within_columns(self, first: int, last: int) -> LipRegion | None:
        """The region without its pixels outside columns ``first`` to ``last``; None when
        nothing is left."""
        x0, _, x1, _ = self.box
        if first <= x0 and x1 <= last:
            return self
        mask = self.mask.copy()
        mask[:, : max(0, first)] = False
        mask[:, last + 1 :] = False
        if not mask.any():
            return None
        ys, xs = np.nonzero(mask)
        box = (int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max()))
        return LipRegion(box=box, mask=mask, peak=self.peak)


def _components(lip: np.ndarray):
    return cv2.connectedComponentsWithStats(lip.view(np.uint8), connectivity=8)


def _region(mask: np.ndarray, peak: tuple[int, int] | None, min_area: int) -> LipRegion | None:
    if mask.sum() < min_area:
        return None
    ys, xs = np.nonzero(mask)
    box = (int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max()))
    return LipRegion(box=box, mask=mask, peak=peak)


def locate_mouth(
    lip: np.ndarray,
    m: np.ndarray,
    prior: np.ndarray | None = None,
    zone: np.ndarray | None = None,
    min_area: int = 12,
    params: MFilterParams = MFilterParams(),
) -> LipRegion | None:
    """Initial localisation: the connected lip component through the maximum of M, weighted
    by ``prior`` (H, W, 0..1: how likely the face's landmarks make a mouth there) when given,
    so that a longer reddish run elsewhere (a nostril's rim, a collar) does not win over the
    mouth where the face has it.

    The mouth is closed at first (the paper asks the speaker to start so): narrow
    bridges to other reddish areas are cut (see _trim_bridges), and for a still
    with an open mouth the facing lip is joined (see _facing_lip). None when there
    is no lip pixel or the component is tiny.
    """
    if not lip.any():
        return None
    score = m if prior is None else m * prior
    py, px = divmod(int(np.argmax(score)), m.shape[1])
    if score[py, px] <= 0:
        return None
    _, labels, stats, _ = _components(lip)
    own = int(labels[py, px])
    mask = _trim_bridges(labels == own, py)
    facing = _facing_lip(labels, stats, mask)
    if facing:
        mask |= np.isin(labels, list(facing))
    if zone is not None:
        # The mouth's other parts where the face has its mouth: a smile's lips split by the
        # teeth, a lip broken by a highlight.
        joined = _zone_components(labels, stats, zone, int(mask.sum()), params)
        mask |= np.isin(labels, joined)
    return _region(mask, (px, py), min_area)


def _zone_components(
    labels: np.ndarray, stats: np.ndarray, zone: np.ndarray, area: int, params: MFilterParams
) -> list[int]:
    inside = np.bincount(labels[zone], minlength=len(stats))
    return [
        lab
        for lab in range(1, len(stats))
        if stats[lab, 4] >= params.zone_min_area * area and inside[lab] >= params.zone_share * stats[lab, 4]
    ]


def follow_mouth(
    lip: np.ndarray,
    linked_points: np.ndarray,
    link_box: tuple[int, int, int, int],
    min_area: int = 12,
) -> LipRegion | None:
    """Tracking: the lip components at the Lucas-Kanade points or inside the box they predict.

    ``linked_points`` (N, 2) are outer-lip points followed from the previous frame,
    ``link_box`` (x0, y0, x1, y1) the mouth box moved with them. Joining every
    component they touch is how an upper and a lower lip that have separated (an
    open [a]) are read as one mouth.
    """
    if not lip.any():
        return None
    _, labels, stats, _ = _components(lip)
    keep, box = _linked_components(labels, stats, np.asarray(linked_points, np.float64), link_box, min_area)
    if box[0] < 0:
        return None
    return LipRegion(box=box, mask=keep[labels], peak=None)


@kernel("i4[:, :], i4[:, :], f8[:, :], UniTuple(i8, 4), i8")
def _linked_components(labels, stats, points, link_box, min_area):
    """follow_mouth's choice, compiled: which components are kept (those within 2 pixels of a
    point, since the points sit on the contour, the edge of a component; those of at least
    ``min_area`` pixels that lie mostly, 60 %, inside the link box), and the union of their
    boxes ((-1, -1, -1, -1) when none is kept or they are tiny)."""
    h, w = labels.shape
    n = stats.shape[0]
    keep = np.zeros(n, np.bool_)
    for p in range(points.shape[0]):
        px, py = int(np.rint(points[p, 0])), int(np.rint(points[p, 1]))
        if not (0 <= px < w and 0 <= py < h):
            continue
        for dy in range(-2, 3):
            for dx in range(-2, 3):
                keep[labels[min(max(py + dy, 0), h - 1), min(max(px + dx, 0), w - 1)]] = True
    bx0, by0, bx1, by1 = link_box
    area, box = 0, (w, h, -1, -1)
    for k in range(1, n):
        x, y, bw, bh, a = stats[k, 0], stats[k, 1], stats[k, 2], stats[k, 3], stats[k, 4]
        ix = max(min(x + bw - 1, bx1) - max(x, bx0) + 1, 0)
        iy = max(min(y + bh - 1, by1) - max(y, by0) + 1, 0)
        if a >= min_area and ix * iy >= 0.6 * bw * bh:
            keep[k] = True
        if keep[k]:
            area += a
            box = (min(box[0], x), min(box[1], y), max(box[2], x + bw - 1), max(box[3], y + bh - 1))
    keep[0] = False  # the background label
    if area == 0 or area < min_area:
        return keep, (-1, -1, -1, -1)
    return keep, box


def extend_corners(
    region: LipRegion,
    lip_like: Callable[[tuple[slice, slice]], np.ndarray],
    reach: float = MFilterParams.corner_reach,
) -> LipRegion:
    """The mouth grown sideways into lip-like pixels connected to it; ``lip_like`` gives
    the lip-like pixels of a window (rows, columns) of the image (see kmeans.lip_like).

    Lip hue fades toward the corners (and a corner in shade loses more of it), so the
    lip class stops short of them. Beside the box, within its rows and at most ``reach``
    of its width out, pixels that lean toward the lips and touch the mouth are taken in;
    above, below and between the lips nothing changes (philtrum, chin, the opening).
    """
    x0, y0, x1, y1 = region.box
    w = region.mask.shape[1]
    ext = int(np.ceil(reach * (x1 - x0 + 1)))
    # Only the box's rows can change, and no mouth pixel lies outside them: the
    # components are found in that band, from ext left of the box to ext right of it.
    bx0, bx1 = max(0, x0 - ext), min(w, x1 + 1 + ext)
    mouth = region.mask[y0 : y1 + 1, bx0:bx1]
    band = lip_like((slice(y0, y1 + 1), slice(bx0, bx1)))
    band[:, x0 - bx0 : x1 + 1 - bx0] = False
    if not band.any():
        return region
    _, labels, stats, _ = _components(mouth | band)
    mask = region.mask.copy()
    left, right = _grow_band(mask[y0 : y1 + 1, bx0:bx1], mouth, labels, stats)
    return LipRegion(box=(min(x0, left + bx0), y0, max(x1, right + bx0), y1), mask=mask, peak=region.peak)


@kernel("b1[:, :], b1[:, :], i4[:, :], i4[:, :]")
def _grow_band(mask, mouth, labels, stats):
    """extend_corners' growth, compiled: the band's components that hold mouth pixels added to
    ``mask`` (in place), and their leftmost and rightmost columns."""
    h, w = labels.shape
    keep = np.zeros(stats.shape[0], np.bool_)
    for r in range(h):
        for c in range(w):
            if mouth[r, c]:
                keep[labels[r, c]] = True
    keep[0] = False
    for r in range(h):
        for c in range(w):
            if keep[labels[r, c]]:
                mask[r, c] = True
    left, right = w, -1
    for k in range(1, stats.shape[0]):
        if keep[k]:
            left, right = min(left, stats[k, 0]), max(right, stats[k, 0] + stats[k, 2] - 1)
    return left, right


def _facing_lip(labels: np.ndarray, stats: np.ndarray, mouth: np.ndarray) -> set[int]:
    """Without tracked points (a first frame, a still), the other lip of an open mouth:
    the largest component right above, and the largest right below, the mouth that
    spans most of the same columns and lies inside the region. (One that runs off the
    region is no lip: the region holds the mouth with margins around it. On the tpsmm
    clip's first frames a shaded nasolabial fold, larger than the thin upper lip, was
    joined: outer upper point 32 % off.)"""
    ys, xs = np.nonzero(mouth)
    x0, x1, y0, y1 = xs.min(), xs.max(), ys.min(), ys.max()
    width, area = x1 - x0 + 1, int(mouth.sum())
    own = set(np.unique(labels[mouth]).tolist())
    best: dict[str, tuple[int, int]] = {}
    for lab in range(1, len(stats)):
        if lab in own:
            continue
        x, y, bw, bh, a = stats[lab]
        if x == 0 or y == 0 or x + bw == labels.shape[1] or y + bh == labels.shape[0]:
            continue  # runs off the region
        overlap = min(x + bw - 1, x1) - max(x, x0) + 1
        above, below = y0 - (y + bh - 1), y - y1
        gap = max(above, below)
        if a >= 0.2 * area and overlap >= 0.6 * min(bw, width) and 0 < gap <= 0.6 * width:
            side = "above" if above > 0 else "below"
            if side not in best or a > best[side][1]:
                best[side] = (lab, int(a))
    return {lab for lab, _ in best.values()}


def _trim_bridges(mask: np.ndarray, peak_row: int, fraction: float = 0.15) -> np.ndarray:
    """Cut the component at narrow rows above and below the row of the M maximum.

    On first sight (no Lucas-Kanade points yet) the mouth is closed, as the paper
    asks, so it is one band of wide rows; a philtrum or a chin shadow joins other
    reddish areas to it through rows with few lip pixels.
    """
    counts = mask.sum(axis=1)
    band = counts[max(0, peak_row - 2) : peak_row + 3]
    threshold = fraction * float(band.max())
    lo = hi = peak_row
    while lo > 0 and counts[lo - 1] >= threshold:
        lo -= 1
    while hi < len(counts) - 1 and counts[hi + 1] >= threshold:
        hi += 1
    out = np.zeros_like(mask)
    out[lo : hi + 1] = mask[lo : hi + 1]
    return out

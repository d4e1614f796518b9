"""Lip corners: from the lip map, extended along the dark line between the lips.

Lip hue fades toward the corners, so the lip class stops short of them; the
line where the lips meet (closed mouth) or the cavity and its shadowed
commissures (open mouth) stay darker than the skin right to the corner. The
corners are therefore the outermost points of the dark region that runs through
the middle of the mouth, when it reaches further out than the lip map.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .kernels import kernel


@dataclass(frozen=True)
class CornerParams:
    """Tuning of the corners' search."""

    #: How far beyond the lip map's corners the dark line may reach, as a fraction of the lip
    #: map's width.
    max_extension: float = 0.25
    #: A commissure often ends in a small shadow, a pocket beyond the faint line that leads to
    #: it (a smile's corner on the lit side, where the lip hue and the line between the lips
    #: fade before the mouth ends). The pocket must be this much darker than the faintest part
    #: of the way to it (levels of L), along a valley: a row darker by ``valley_depth`` than
    #: the rows ``valley_reach`` above and below it.
    pocket_depth: float = 20.0
    valley_depth: float = 6.0
    valley_reach: int = 3
    #: The line where the lips meet runs along the mouth (the region is level with the head):
    #: a walk that has climbed or fallen more than this many rows a column walked (beyond one
    #: row) has left it down a fold of an aged face or a smile's crease (see TUNING.md).
    max_slope: float = 0.8
    #: Where a corner is reported from the line's end the chain found it at, in fractions of
    #: the mouth's width: inward along the corners' line and down across it. Annotators and
    #: landmarkers put the commissure there, a little inside and below where the dark line
    #: fades (both of the dev corpus' references; see TUNING.md). Only what a run reports
    #: moves (reported_corners, after the feedback loop, which checks the line's ends).
    reported_inward: float = 0.01
    reported_down: float = 0.015


def mouth_axes(points: dict) -> tuple[float, np.ndarray, np.ndarray]:
    """A mouth's frame from its corners (``points``: name -> (x, y)): its width and the unit
    vectors along the corners' line (left to right) and across it (down, toward the chin); for
    corners that coincide, a width of 0 and no directions (zero vectors)."""
    left = np.asarray(points["corner_left"], float)
    right = np.asarray(points["corner_right"], float)
    width = float(np.linalg.norm(right - left))
    if width == 0.0:
        return 0.0, np.zeros(2), np.zeros(2)
    along = (right - left) / width
    return width, along, np.array([-along[1], along[0]])


def reported_corners(points: dict, params: CornerParams) -> dict:
    """``points`` (name -> (x, y)) with both corners moved to where they are reported
    (CornerParams.reported_inward and reported_down), in the mouth's own frame (mouth_axes):
    along the corners' line and across it, at any tilt. The other points are kept."""
    width, along, across = mouth_axes(points)
    if width == 0.0:
        return dict(points)
    down = across * params.reported_down * width
    inward = along * params.reported_inward * width
    moved = dict(points)
    moved["corner_left"] = tuple(float(v) for v in np.asarray(points["corner_left"], float) + inward + down)
    moved["corner_right"] = tuple(float(v) for v in np.asarray(points["corner_right"], float) - inward + down)
    return moved


def _search_window(luminance: np.ndarray, box: tuple[int, int, int, int], max_extension: float):
    """The smoothed luminance where the dark line is searched, the box's rows and a
    little beyond its sides, with its origin (x, y) in the image."""
    h, w = luminance.shape
    x0, y0, x1, y1 = box
    ext = int(np.ceil(max_extension * (x1 - x0 + 1)))
    sx0, sx1 = max(0, x0 - ext), min(w - 1, x1 + ext)
    sy0, sy1 = max(0, y0 - 1), min(h - 1, y1 + 1)
    return cv2.GaussianBlur(luminance[sy0 : sy1 + 1, sx0 : sx1 + 1], (0, 0), 0.7), (sx0, sy0)


def dark_line(
    luminance: np.ndarray,
    box: tuple[int, int, int, int],
    skin_luminance: float,
    window=None,
    params: CornerParams = CornerParams(),
) -> np.ndarray | None:
    """Boolean mask of the dark region through the middle of the mouth, or None.

    The threshold is halfway between the darkest point of the mouth's middle
    columns (the line between closed lips, or the cavity) and the skin. The region
    is searched in the box's rows and a little beyond its sides (``window``: that
    search window from :func:`_search_window`, when the caller has it already).
    """
    window, (sx0, sy0) = window or _search_window(luminance, box, params.max_extension)
    x0, _, x1, _ = box
    bw = x1 - x0 + 1
    region = _dark_region(window, x0 + bw // 3 - sx0, x1 - bw // 3 - sx0, float(skin_luminance))
    if region is None:
        return None
    out = np.zeros(luminance.shape, bool)
    wh, ww = window.shape
    out[sy0 : sy0 + wh, sx0 : sx0 + ww] = region
    return out


@kernel("f4[:, :], i8, i8, f8")
def _dark_region(window, mid0, mid1, skin_luminance):
    """dark_line in the search window, compiled: the 8-connected region of pixels darker than
    the threshold that holds the darkest pixel of the middle columns (the first of equals in
    raster order), or None (no middle column; too little contrast, 12 levels)."""
    h, w = window.shape
    darkest, seed_y, seed_x = np.inf, -1, -1
    for r in range(h):
        for c in range(max(0, mid0), min(w, mid1 + 1)):
            if window[r, c] < darkest:
                darkest, seed_y, seed_x = window[r, c], r, c
    if seed_y < 0 or skin_luminance - darkest < 12.0:
        return None
    # The threshold in the window's single precision, as numpy compared it.
    threshold = np.float32(0.5 * (darkest + skin_luminance))
    region = np.zeros((h, w), np.bool_)
    if not window[seed_y, seed_x] < threshold:
        return None
    stack = [(seed_y, seed_x)]
    region[seed_y, seed_x] = True
    while stack:
        r, c = stack.pop()
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and not region[rr, cc] and window[rr, cc] < threshold:
                    region[rr, cc] = True
                    stack.append((rr, cc))
    return region


def _walk(line: np.ndarray, corner: tuple[float, float], outward: int, max_steps: int, max_slope: float):
    """Follow the dark line column by column from ``corner``; stop where it ends or turns
    off the mouth's line.

    In each column the line is the dark rows within a row of the previous column's (so it
    grows by at most two rows a column, and a shadow it runs into does not stop it by its
    height: stopping at a taller run was measured worse, TUNING.md); a run whose middle has
    moved more than ``max_slope`` rows a column (and a row) from where the walk began is a
    fold the line has run down.
    """
    found = _walk_line(line, float(corner[0]), float(corner[1]), outward, max_steps, float(max_slope))
    return None if found[0] < 0 else (float(found[0]), float(found[1]))


@kernel("b1[:, :], f8, f8, i8, i8, f8")
def _walk_line(line, cx, cy, outward, max_steps, max_slope):
    """_walk compiled (a few cells a column): the end (x, y), or (-1, -1) when the corner's
    column has no dark row."""
    h, w = line.shape
    x = int(round(cx))
    if not 0 <= x < w:
        return -1.0, -1.0
    # The run of the lip map's corner column nearest its ordinate.
    y, best_distance = -1, np.inf
    for r in range(h):
        if line[r, x] and abs(r - cy) < best_distance:
            y, best_distance = r, abs(r - cy)
    if y < 0:
        return -1.0, -1.0
    a = b = y
    while a - 1 >= 0 and line[a - 1, x]:
        a -= 1
    while b + 1 < h and line[b + 1, x]:
        b += 1
    best_x, best_y = float(x), 0.5 * (a + b)
    start_y = best_y
    for step in range(1, max_steps + 1):
        x += outward
        if not 0 <= x < w:
            break
        na = nb = -1
        for r in range(max(0, a - 1), min(h, b + 2)):
            if line[r, x]:
                if na < 0:
                    na = r
                nb = r
        if na < 0:
            break
        if abs(0.5 * (na + nb) - start_y) > max_slope * step + 1.0:
            break
        a, b = na, nb
        best_x, best_y = float(x), 0.5 * (a + b)
    return best_x, best_y


def _pocket(smooth: np.ndarray, corner: tuple[float, float], outward: int, max_steps: int, p: CornerParams):
    """The deepest dip of the luminance valley running outward from ``corner`` in the
    smoothed search window (the point most below the faintest point before it), when it
    is a pocket (CornerParams.pocket_depth below), or None.

    Column by column the valley's row moves by at most one; the valley ends where it is
    no longer ``valley_depth`` deeper than the rows ``valley_reach`` above and below.
    """
    cx, cy = int(round(corner[0])), int(round(corner[1]))
    x, y, depth = _valley(smooth, cx, cy, outward, max_steps, float(p.valley_depth), int(p.valley_reach))
    return (x, y) if depth >= p.pocket_depth else None


@kernel("f4[:, :], i8, i8, i8, i8, f8, i8")
def _valley(smooth, x, y, outward, max_steps, valley_depth, valley_reach):
    """_pocket compiled (a few cells a column): the deepest dip (x, y) and its depth below the
    faintest point before it (0 when there is none)."""
    h, w = smooth.shape
    k = valley_reach
    if not (0 <= x < w and k <= y < h - k) or max_steps <= 0:
        return -1.0, -1.0, 0.0
    faintest = float(smooth[y, x])
    best_x, best_y, depth = -1.0, -1.0, 0.0
    for _ in range(max_steps):
        x += outward
        if not 0 <= x < w:
            break
        lo, hi = max(k, y - 1), min(h - k - 1, y + 1)
        # Differences of levels in double precision (the maps are float32).
        y, value = lo, float(smooth[lo, x])
        for r in range(lo + 1, hi + 1):
            if smooth[r, x] < value:
                y, value = r, float(smooth[r, x])
        if min(float(smooth[y - k, x]), float(smooth[y + k, x])) - value < valley_depth:
            break
        faintest = max(faintest, value)
        if faintest - value > depth:
            best_x, best_y, depth = float(x), float(y), faintest - value
    return best_x, best_y, depth


def side_skin(luminance: np.ndarray, skin: np.ndarray, box: tuple[int, int, int, int]) -> tuple[float, float]:
    """Mean luminance of the ``skin`` pixels (a boolean map) left and right of the box's
    middle: the whole skin's where a side has none, the whole region's without skin."""
    left, right = _side_means(luminance, skin, (box[0] + box[2] + 1) // 2)
    return left, right


@kernel("f4[:, :], b1[:, :], i8")
def _side_means(luminance, skin, middle):
    """side_skin compiled: one pass summing the skin's luminance left and right of ``middle``."""
    h, w = luminance.shape
    sums, counts = np.zeros(2), np.zeros(2, np.int64)
    for r in range(h):
        for c in range(w):
            if skin[r, c]:
                side = 0 if c < middle else 1
                sums[side] += luminance[r, c]
                counts[side] += 1
    total = counts[0] + counts[1]
    whole = (sums[0] + sums[1]) / total if total else luminance.mean()
    return (
        sums[0] / counts[0] if counts[0] else whole,
        sums[1] / counts[1] if counts[1] else whole,
    )


def refine_corners(
    luminance: np.ndarray,
    box: tuple[int, int, int, int],
    left: tuple[float, float],
    right: tuple[float, float],
    skin_luminance: tuple[float, float],
    reach: tuple[int, int] | None = None,
    params: CornerParams = CornerParams(),
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Corners moved to the ends of the dark line through the mouth.

    From each lip-map corner the line is followed outward (see :func:`_walk`) for at
    most ``max_extension`` of the mouth width; a corner where no line is found stays. From
    there, a shadow pocket at the end of a fainter valley (see :func:`_pocket`), within
    the same reach, is the corner.
    ``skin_luminance``: the skin's luminance on the left and on the right of the mouth.
    Each side's line is thresholded against its own side's skin: under side light (or a
    head turned from the light) the shaded cheek is darker than the skin's mean and,
    against the mean, would count as part of the line.
    ``reach``: the first and last column a corner may reach (the face's own limits).
    """
    steps = int(np.ceil(params.max_extension * (box[2] - box[0] + 1)))
    window = _search_window(luminance, box, params.max_extension)  # the same for both sides
    lines = _side_lines(luminance, box, skin_luminance, window)
    out = []
    for corner, outward, line in ((left, -1, lines[0]), (right, +1, lines[1])):
        limit = steps if reach is None else min(steps, _columns_left(corner[0], outward, reach))
        out.append(_to_end(line, window, corner, outward, limit, params))
    return out[0], out[1]


def line_ends(
    luminance: np.ndarray,
    box: tuple[int, int, int, int],
    skin_luminance: tuple[float, float],
    reach: tuple[int, int],
    params: CornerParams = CornerParams(),
) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """The corners as the ends of the dark line through the mouth, followed from its middle
    (the box's middle column) outward to each side (see :func:`_walk`, :func:`_pocket`), within
    the columns ``reach`` allows; None when the middle column holds no dark line.

    For a mouth started from where the face's landmarks put it rather than from the lip map:
    the detected corners are a tenth of the mouth's width off, so the line is followed from the
    middle, not from them."""
    x0, y0, x1, y1 = box
    window = _search_window(luminance, box, params.max_extension)
    middle = 0.5 * (x0 + x1)
    out = []
    for outward, line in zip((-1, +1), _side_lines(luminance, box, skin_luminance, window), strict=True):
        if line is None:
            return None
        column = np.flatnonzero(line[:, int(round(middle))])
        if column.size == 0:
            return None
        start = (middle, float(column[np.argmin(np.abs(column - 0.5 * (y0 + y1)))]))
        out.append(_to_end(line, window, start, outward, _columns_left(middle, outward, reach), params))
    return out[0], out[1]


def _side_lines(luminance, box, skin_luminance, window) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The dark line thresholded against each side's own skin (one line when they are equal)."""
    left = dark_line(luminance, box, skin_luminance[0], window)
    if skin_luminance[1] == skin_luminance[0]:
        return left, left
    return left, dark_line(luminance, box, skin_luminance[1], window)


def _columns_left(x: float, outward: int, reach: tuple[int, int]) -> int:
    """How many columns from ``x`` outward (-1 left, +1 right) the reach allows."""
    return max(0, int(x - reach[0] if outward < 0 else reach[1] - x))


def _to_end(
    line, window, start: tuple[float, float], outward: int, limit: int, params: CornerParams
) -> tuple[float, float]:
    """From ``start`` the dark line followed outward for at most ``limit`` columns (``start``
    itself where it holds none), then a shadow pocket within what is left of the limit."""
    smooth, (sx0, sy0) = window
    found = (_walk(line, start, outward, limit, params.max_slope) if line is not None else None) or start
    used = int(abs(found[0] - start[0]))
    pocket = _pocket(smooth, (found[0] - sx0, found[1] - sy0), outward, limit - used, params)
    return (pocket[0] + sx0, pocket[1] + sy0) if pocket is not None else found

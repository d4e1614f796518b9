"""Vertical-move snakes for the outer and inner lip contours (section 2.2).

Each contour is two open curves (upper lip, lower lip) of ``points_per_lip``
control points (the paper's 2 x 16 = 32) at fixed abscissae between the two
corners; the corners are fixed and every other point moves vertically only. A
point is driven by

* the internal force: elasticity (first differences) and curvature (second
  differences), solved semi-implicitly as in Kass et al. (1987), so the
  (n x n) system matrix is inverted once;
* the external force: the vertical derivative of a potential built from the
  spatial gradients of the hue U and of the luminance L, with the sign that
  matches the expected transition (skin above lip, lip above cavity, ...);
* the constraint force: a pull toward the gravity centre of the lip box.

The iterations run compiled (numba), each point's force read from the potential's
column at its abscissa (fixed) by linear interpolation in x and y.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from ..errors import AnalysisError
from . import small
from .kernels import kernel


@dataclass(frozen=True)
class SnakeParams:
    points_per_lip: int = 16
    #: Internal force weights (elasticity, curvature) and the step inverse gamma.
    elasticity: float = 0.4
    curvature: float = 0.6
    step: float = 1.0
    #: External force weights for the hue and luminance gradients.
    hue_weight: float = 1.0
    #: Measured on the synthetic bench and the dev clips: a light luminance term (lighting
    #: makes its edges shift) and a stronger one on the inner contour (dark cavity, lip line).
    luminance_weight: float = 0.1
    #: ... and for the inner contour, whose luminance term draws it into dark areas.
    inner_luminance_weight: float = 0.25
    #: Constraint force toward the box centre, per pixel of distance.
    centre_pull: float = 0.01
    #: Gaussian smoothing of the potential (pixels): the capture range.
    smoothing: float = 1.5
    #: Few iterations: the start from the lip map is within a few pixels, and more let the
    #: curves creep along weak edges (measured: TUNING.md).
    iterations: int = 9
    tolerance: float = 0.15
    #: The initial outer curves' fit leaves out the lip map's columns further from a first fit
    #: than this many times the median distance, and than this many pixels (a chin's tail, a
    #: lip missing from the lip map on a lit side).
    outlier_factor: float = 2.0
    outlier_floor: float = 2.0
    #: Inner contour: horizontal shrink about the mouth centre.
    inner_width_scale: float = 0.9


@lru_cache(maxsize=32)
def _system_inverse(n: int, elasticity: float, curvature: float, step: float) -> np.ndarray:
    """(K + step I)^-1 for an open curve of n points whose two ends are fixed."""
    d1 = np.diff(np.eye(n), axis=0)
    d2 = np.diff(np.eye(n), n=2, axis=0)
    k = elasticity * d1.T @ d1 + curvature * d2.T @ d2 + step * np.eye(n)
    k[0] = 0.0
    k[-1] = 0.0
    k[0, 0] = k[-1, -1] = 1.0
    return np.linalg.inv(k)


@lru_cache(maxsize=32)
def _pair_system(n: int, elasticity: float, curvature: float, step: float):
    """The two curves of a contour solved together: the block-diagonal inverse with the
    columns of the four fixed ends zeroed, its row sums, and those ends' columns.

    One iteration is then new = free @ rhs + row_sums * (pull * centre) + ends @ y_ends:
    the fixed ends' part and the centre pull's are constant over the iterations."""
    inv = _system_inverse(n, elasticity, curvature, step)
    pair = np.zeros((2 * n, 2 * n))
    pair[:n, :n] = pair[n:, n:] = inv
    ends_at = [0, n - 1, n, 2 * n - 1]
    ends = pair[:, ends_at].copy()
    pair[:, ends_at] = 0.0
    return pair, pair.sum(axis=1), ends, ends_at


def gradient_maps(hue: np.ndarray, luminance: np.ndarray, smoothing: float):
    """Vertical derivatives dU/dy and dL/dy of the smoothed maps, each scaled to about -1..1,
    and the smoothed luminance in the same scale as its derivative (its valleys attract
    the inner contour)."""
    sigma = max(0.5, float(smoothing))

    def scaled(image):
        smooth = cv2.GaussianBlur(image, (0, 0), sigma)
        g = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3, scale=1.0 / 8.0)
        # Normalised by the 99th percentile of |g| (on every other pixel, for speed), so
        # hue and luminance weigh as their weights say whatever the contrast.
        sample = np.abs(g[::2, ::2]).ravel()
        k = int(0.99 * (sample.size - 1))
        scale = float(np.partition(sample, k)[k]) + 1e-3
        return g / scale, smooth, scale

    hue_dy, _, _ = scaled(hue)
    lum_dy, lum_smooth, lum_scale = scaled(luminance)
    return hue_dy, lum_dy, lum_smooth / lum_scale


@kernel
def _force(potentials, curve, x0, fx, y):
    """-dP/dy of curve ``curve``'s potential at (x0 + fx, y): central differences down the
    column (interpolated linearly in x), zero on the first and last rows, interpolated
    linearly in y."""
    rows = potentials.shape[1]

    def column(r):
        return potentials[curve, r, x0] * (1.0 - fx) + potentials[curve, r, x0 + 1] * fx

    def slope(r):
        return 0.0 if r == 0 or r == rows - 1 else 0.5 * (column(r - 1) - column(r + 1))

    row = int(y)
    return slope(row) + (slope(row + 1) - slope(row)) * (y - row)


@kernel("f8[:], f4[:, :, :], f8[:], f8[:, :], f8, f8[:], f8[:], f8[:], i8, f8")
def _iterate_pair(y, potentials, xs, free, keep, constant, floor, ceiling, iterations, tolerance):
    """converge_pair's iterations on ``y`` (2n: the upper curve, then the lower), in place:
    the semi-implicit step new = free @ (keep y + f(y)) + constant, then the curves kept in
    order and between ``floor`` and ``ceiling`` (n,; empty: none). Returns the iterations
    used, or -1 when a point is not a number (a diverged snake).

    (Compiled: in numpy each of an iteration's dozen steps on these 32 numbers costs more in
    the call than in the arithmetic; see small.py.)"""
    m = y.size
    n = m // 2
    _, rows, width = potentials.shape
    top = rows - 1.001  # y stays below the last row, so the row below it can be read
    x0 = np.empty(n, np.intp)
    fx = np.empty(n)
    for i in range(n):
        x = min(max(xs[i], 0.0), width - 1.001)
        x0[i] = int(x)
        fx[i] = x - x0[i]
    rhs = np.empty(m)
    new = np.empty(m)
    used = 0
    for it in range(1, iterations + 1):
        used = it
        for i in range(m):
            if not np.isfinite(y[i]):
                return -1
            k = i % n
            rhs[i] = keep * y[i] + _force(potentials, i // n, x0[k], fx[k], min(max(y[i], 0.0), top))
        moved = 0.0
        for i in range(m):
            total = constant[i]
            for j in range(m):
                total += free[i, j] * rhs[j]
            new[i] = total
        for i in range(n):
            if floor.size:
                new[i] = max(new[i], floor[i])
            if ceiling.size:
                new[n + i] = min(new[n + i], ceiling[i])
            new[n + i] = max(new[n + i], new[i])
        for i in range(m):
            moved = max(moved, abs(new[i] - y[i]))
            y[i] = new[i]
        if moved < tolerance:
            break
    return used


def converge_pair(
    upper: np.ndarray,
    lower: np.ndarray,
    xs: np.ndarray,
    potentials: np.ndarray,
    centre_y: float,
    params: SnakeParams,
    floor: np.ndarray | None = None,
    ceiling: np.ndarray | None = None,
    centre_pull: float | None = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Move the interior points of the two curves of a contour vertically to the minima
    of their potentials, both at once (one block-diagonal system).

    ``upper``, ``lower`` (n,) initial ordinates, ends fixed; ``xs`` (n,) abscissae;
    ``potentials`` (2, H, W), one map per curve. The lower curve never rises above the upper one,
    and both stay between ``floor`` and ``ceiling`` (n,) when given (the outer contour,
    for the inner one). Returns (upper, lower, iterations).
    """
    n = len(xs)
    free, row_sums, ends, ends_at = _pair_system(n, params.elasticity, params.curvature, params.step)
    pull = params.centre_pull if centre_pull is None else centre_pull
    y = np.concatenate([upper, lower]).astype(np.float64)
    # new = free @ rhs + constant with rhs = (step - pull) y + f: see _pair_system.
    constant = row_sums * (pull * centre_y) + ends @ y[ends_at]
    none = np.empty(0)
    it = _iterate_pair(
        y,
        potentials,
        np.asarray(xs, np.float64),
        free,
        params.step - pull,
        constant,
        none if floor is None else np.asarray(floor, np.float64),
        none if ceiling is None else np.asarray(ceiling, np.float64),
        params.iterations,
        params.tolerance,
    )
    if it < 0:
        raise AnalysisError("snake diverged")
    return y[:n], y[n:], it


@dataclass
class Contour:
    """A lip contour: abscissae and the upper and lower curves' ordinates (working pixels)."""

    xs: np.ndarray  # (n,)
    upper: np.ndarray  # (n,)
    lower: np.ndarray  # (n,)

    def polygon(self) -> np.ndarray:
        """Closed polygon (2n - 2, 2): upper curve left to right, then lower right to left."""
        n = len(self.xs)
        out = np.empty((2 * n - 2, 2))
        out[:n, 0], out[:n, 1] = self.xs, self.upper
        out[n:, 0], out[n:, 1] = self.xs[-2:0:-1], self.lower[-2:0:-1]
        return out

    def at(self, x: float) -> tuple[float, float]:
        """Upper and lower ordinates at abscissa x (linear interpolation)."""
        return float(np.interp(x, self.xs, self.upper)), float(np.interp(x, self.xs, self.lower))


def edge_potentials(hue_dy: np.ndarray, lum_dy: np.ndarray, lum: np.ndarray, params: SnakeParams):
    """Potentials whose minima are the four lip edges, from the signed vertical gradients.

    Going down the image: skin -> lip lowers U (upper outer edge), lip -> skin raises
    it (lower outer edge), lip -> cavity or teeth raises it to 255 (upper inner edge),
    cavity -> lip lowers it (lower inner edge). Luminance edges help where the hue
    contrast is weak; their sign depends on the lighting, so their magnitude is used,
    except for the upper outer edge where the lip is darker than the skin above. The
    inner contours are drawn into dark areas (the cavity, the line where closed lips meet).
    """
    wu, wl = params.hue_weight, params.luminance_weight
    wi = params.inner_luminance_weight
    # One (4, H, W) array: each contour's two maps are then one (2, H, W) slice, which
    # the force sampling reads in one gather.
    maps = np.empty((4, *hue_dy.shape), np.float32)
    maps[0] = wu * hue_dy + wl * lum_dy  # outer, upper curve
    maps[1] = -wu * hue_dy - wl * np.abs(lum_dy)  # outer, lower curve
    maps[2] = -wu * hue_dy + wi * lum  # inner, upper curve
    maps[3] = wu * hue_dy + wi * lum  # inner, lower curve
    return maps


def _spaced(start: float, stop: float, n: int) -> np.ndarray:
    """np.linspace(start, stop, n), computed as it does, without its overhead."""
    out = np.arange(n) * ((stop - start) / (n - 1)) + start
    out[-1] = stop
    return out


def initial_outer(
    left: tuple[float, float],
    right: tuple[float, float],
    top_profile: np.ndarray,
    bottom_profile: np.ndarray,
    profile_x0: int,
    n: int,
    params: SnakeParams = SnakeParams(),
) -> Contour:
    """Outer snake on cubic curves through the corners fitted to the lip map's top and bottom.

    ``top_profile`` / ``bottom_profile``: per column from ``profile_x0``, the first and
    last lip row of the mouth component (NaN where the column has none).
    """
    xs = _spaced(left[0], right[0], n)
    (lx, ly), (rx, ry) = (float(v) for v in left), (float(v) for v in right)
    upper, lower = (
        _fit_cubic(
            np.asarray(p, np.float64),
            profile_x0,
            lx,
            ly,
            rx,
            ry,
            xs,
            params.outlier_factor,
            params.outlier_floor,
        )
        for p in (top_profile, bottom_profile)
    )
    upper[0] = lower[0] = ly
    upper[-1] = lower[-1] = ry
    return Contour(xs, upper, np.maximum(lower, upper))


@kernel
def _cubic(coef, t):
    return ((coef[0] * t + coef[1]) * t + coef[2]) * t + coef[3]


@kernel
def _add_row(normal, rhs, t, y, sign):
    """The normal equations of a cubic plus (sign 1) or less (-1) the point (t, y)."""
    terms = (t * t * t, t * t, t, 1.0)
    for i in range(4):
        rhs[i] += sign * terms[i] * y
        for j in range(4):
            normal[i, j] += sign * terms[i] * terms[j]


@kernel("f8[:], i8, f8, f8, f8, f8, f8[:], f8, f8")
def _fit_cubic(profile, x0, left_x, left_y, right_x, right_y, xs, outlier_factor, outlier_floor):
    """A profile's least-squares cubic at ``xs``: its columns (NaN ones left out) and the two
    corners, each weighing as three columns, in the centred and scaled abscissa t (for the
    conditioning of the 4 x 4 normal equations). Fitted again without the columns where the
    lip map runs off the lip (a chin's tail below the lower lip, a faded upper lip on the lit
    side that leaves the lower lip's top as the profile): those further from the first fit
    than ``outlier_factor`` times the median distance, and than ``outlier_floor`` pixels. Under four
    columns: the straight line between the corners."""
    c, half = 0.5 * (left_x + right_x), max(1.0, 0.5 * (right_x - left_x))
    ts, ys = np.empty(profile.size), np.empty(profile.size)
    n = 0
    for i in range(profile.size):
        if np.isfinite(profile[i]):
            ts[n], ys[n] = (i + x0 - c) / half, profile[i]
            n += 1
    if n < 4:
        return np.interp(xs, np.array([left_x, right_x]), np.array([left_y, right_y]))
    normal, rhs = np.zeros((4, 4)), np.zeros(4)
    for i in range(n):
        _add_row(normal, rhs, ts[i], ys[i], 1.0)
    for _ in range(3):
        _add_row(normal, rhs, (left_x - c) / half, left_y, 1.0)
        _add_row(normal, rhs, (right_x - c) / half, right_y, 1.0)
    coef = small.cholesky_solve(small.cholesky(normal), rhs)
    off = np.empty(n)
    for i in range(n):
        off[i] = abs(_cubic(coef, ts[i]) - ys[i])
    limit = max(outlier_floor, outlier_factor * np.median(off))
    far = off > limit
    dropped = int(far.sum())
    if 0 < dropped and n - dropped >= 4:
        for i in range(n):
            if far[i]:
                _add_row(normal, rhs, ts[i], ys[i], -1.0)
        coef = small.cholesky_solve(small.cholesky(normal), rhs)
    out = np.empty(xs.size)
    for k in range(xs.size):
        out[k] = _cubic(coef, (xs[k] - c) / half)
    return out


def converge_outer(contour: Contour, maps, centre_y: float, params: SnakeParams) -> tuple[Contour, int]:
    """Converge the outer snake; ``maps`` are the (4, H, W) potentials from :func:`edge_potentials`."""
    up, lo, it = converge_pair(contour.upper, contour.lower, contour.xs, maps[:2], centre_y, params)
    return Contour(contour.xs, up, lo), it


def _bulge(xs: np.ndarray) -> np.ndarray:
    """1 in the middle of the abscissae ``xs``, 0 at their ends: a parabola's."""
    t = (xs - xs[0]) * (2.0 / max(1e-6, xs[-1] - xs[0])) - 1.0
    return 1.0 - t * t


def lift_outer_upper(contour: Contour, lift: float, maps, centre_y: float, params: SnakeParams) -> Contour:
    """The outer upper curve moved up by ``lift`` pixels in the middle, tapering to the fixed
    corners, and converged again; the lower curve stays as it is."""
    start = Contour(contour.xs, contour.upper - lift * _bulge(contour.xs), contour.lower)
    moved, _ = converge_outer(start, maps, centre_y, params)
    return Contour(contour.xs, np.minimum(moved.upper, contour.lower), contour.lower)


def drop_outer_lower(contour: Contour, drop: float, maps, centre_y: float, params: SnakeParams) -> Contour:
    """The outer lower curve moved down by ``drop`` pixels in the middle, tapering to the fixed
    corners, and converged again; the upper curve stays as it is."""
    start = Contour(contour.xs, contour.upper, contour.lower + drop * _bulge(contour.xs))
    moved, _ = converge_outer(start, maps, centre_y, params)
    return Contour(contour.xs, contour.upper, np.maximum(moved.lower, contour.lower))


def initial_inner(
    outer: Contour, upper_thickness: float, lower_thickness: float, params: SnakeParams
) -> Contour:
    """Inner snake from the converged outer one: shrunk horizontally about the mouth centre
    and moved in from each outer curve by the measured lip thickness, tapering to the corners."""
    cx = 0.5 * (outer.xs[0] + outer.xs[-1])
    xs = cx + (outer.xs - cx) * params.inner_width_scale
    up_o = np.interp(xs, outer.xs, outer.upper)
    lo_o = np.interp(xs, outer.xs, outer.lower)
    t = (xs - cx) / max(1e-6, 0.5 * (outer.xs[-1] - outer.xs[0]))
    taper = 1.0 - t**2
    upper = up_o + upper_thickness * taper
    lower = lo_o - lower_thickness * taper
    mid = 0.5 * (upper + lower)
    upper = np.minimum(upper, np.maximum(mid, up_o))
    lower = np.maximum(lower, upper)
    # The inner corners sit on the outer contour's line between the lips.
    upper[0] = lower[0] = 0.5 * (up_o[0] + lo_o[0])
    upper[-1] = lower[-1] = 0.5 * (up_o[-1] + lo_o[-1])
    return Contour(xs, upper, lower)


def converge_inner(
    inner: Contour, outer: Contour, maps, centre_y: float, params: SnakeParams
) -> tuple[Contour, int]:
    """Converge the inner snake between the outer curves, upper never below lower."""
    up_o = np.interp(inner.xs, outer.xs, outer.upper)
    lo_o = np.interp(inner.xs, outer.xs, outer.lower)
    up, lo, it = converge_pair(
        inner.upper, inner.lower, inner.xs, maps[2:], centre_y, params, up_o, lo_o, centre_pull=0.0
    )
    return Contour(inner.xs, up, lo), it

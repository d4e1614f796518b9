"""Temporal dynamics of the animation channels: outlier rejection and a second-order filter.

The paper notes the clone "moves even too fast" and that, as with PID correctors,
the chain can be given "the right time constant and damping factor". Each channel
goes through

* a centred median of three frames, which removes single-frame outliers (a
  closure on p/b/m lasts several frames at 25-30 fps, a mistracked frame one);
* a second-order low-pass ``w^2 / (s^2 + 2 zeta w s + w^2)`` with ``w = 1 / tau``,
  discretised by the bilinear transform with pre-warping, run causally.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Defaults for speech at 25-30 fps: a 30 ms time constant (natural frequency about
#: 5.3 Hz, above the 2-5 Hz of syllables) and a damping of 0.8 (a step overshoots by
#: about 4 % once discretised at 25 fps: lips that do not bounce, little lag).
TIME_CONSTANT = 0.03
DAMPING = 0.8


@dataclass(frozen=True)
class DynamicsParams:
    time_constant: float = TIME_CONSTANT  # seconds
    damping: float = DAMPING
    reject_outliers: bool = True

    def to_json(self) -> dict:
        return {
            "time_constant": self.time_constant,
            "damping": self.damping,
            "reject_outliers": self.reject_outliers,
        }


def _biquad(fps: float, tau: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the discretised second-order low-pass, a[0] = 1."""
    w = 1.0 / tau
    # Pre-warp so the discrete filter has the analogue one's natural frequency.
    k = w / np.tan(w / (2.0 * fps))
    a0 = k * k + 2 * zeta * w * k + w * w
    b = np.array([w * w, 2 * w * w, w * w]) / a0
    a = np.array([1.0, (2 * w * w - 2 * k * k) / a0, (k * k - 2 * zeta * w * k + w * w) / a0])
    return b, a


def median3(values: np.ndarray) -> np.ndarray:
    """Centred median of three frames along axis 0; the first and last frames are kept."""
    out = values.copy()
    if len(values) >= 3:
        out[1:-1] = np.median(np.stack([values[:-2], values[1:-1], values[2:]]), axis=0)
    return out


def fill_gaps(values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Channels (F, C) with the unknown frames filled: linear between known frames, held
    at the ends; all zero (neutral) when nothing is known."""
    out = np.zeros_like(values, dtype=float)
    idx = np.flatnonzero(known)
    if idx.size == 0:
        return out
    frames = np.arange(len(values))
    for c in range(values.shape[1]):
        out[:, c] = np.interp(frames, idx, values[idx, c])
    return out


def filter_channels(values: np.ndarray, fps: float, params: DynamicsParams = DynamicsParams()) -> np.ndarray:
    """Filtered copy of ``values`` (F, C): outliers rejected, then the second-order filter.

    The filter starts at rest on the first value, so a neutral start stays neutral.
    """
    x = np.asarray(values, float)
    if x.size == 0:
        return x.copy()
    if params.reject_outliers:
        x = median3(x)
    if params.time_constant <= 0:
        return x
    b, a = _biquad(fps, params.time_constant, params.damping)
    y = np.empty_like(x)
    # Direct form I, started in steady state on the first sample.
    x1 = x2 = x[0]
    y1 = y2 = x[0]
    for i in range(len(x)):
        xi = x[i]
        yi = b[0] * xi + b[1] * x1 + b[2] * x2 - a[1] * y1 - a[2] * y2
        y[i] = yi
        x2, x1 = x1, xi
        y2, y1 = y1, yi
    return y

"""Temporal dynamics of the animation channels: outlier rejection and a second-order filter.

The paper notes the clone "moves even too fast" and that, as with PID correctors,
the chain can be given "the right time constant and damping factor". Each channel
goes through

* a centred median of three frames, which removes single-frame outliers (a
  closure on p/b/m lasts several frames at 25-30 fps, a mistracked frame one);
* a second-order low-pass ``w^2 / (s^2 + 2 zeta w s + w^2)`` with ``w = 1 / tau``,
  discretised exactly for a signal held between frames (zero-order hold), run
  causally. (The bilinear transform rings at 25 fps for a cut-off this high.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Defaults for speech at 25-30 fps: a 30 ms time constant (natural frequency about
#: 5.3 Hz, above the 2-5 Hz of syllables) and a damping of 0.8 (a step overshoots by
#: 1.5 %: lips that do not bounce). Measured on the synthetic bench against the exact
#: FAPs (RMS, FAPU, FAPs 3/51/52/53/54): 47/31/53/24/28 with these, 30/30/33/17/22 with
#: no filter, which leaves the frame-to-frame jitter of real footage in.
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


def _expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small matrix: scaling and squaring of a Taylor series."""
    norm = max(1.0, float(np.abs(a).sum(axis=1).max()))
    k = int(np.ceil(np.log2(norm))) + 1
    m = a / 2.0**k
    out, term = np.eye(len(a)), np.eye(len(a))
    for i in range(1, 16):
        term = term @ m / i
        out = out + term
    for _ in range(k):
        out = out @ out
    return out


def _zoh(fps: float, tau: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """State transition (2, 2) and input (2,) of the filter over one frame, input held."""
    w = 1.0 / tau
    a = np.array([[0.0, 1.0], [-w * w, -2.0 * zeta * w]])
    b = np.array([0.0, w * w])
    # exp([[A, B], [0, 0]] T) holds both: Phi = exp(A T), Gamma = integral exp(A t) B dt.
    big = np.zeros((3, 3))
    big[:2, :2], big[:2, 2] = a / fps, b / fps
    e = _expm(big)
    return e[:2, :2], e[:2, 2]


def median3(values: np.ndarray) -> np.ndarray:
    """Centred median of three frames along axis 0; the first and last frames take the
    median of the three at their end (the first frame is the tracker's first sight, the
    likeliest outlier)."""
    out = values.copy()
    if len(values) >= 3:
        out[1:-1] = np.median(np.stack([values[:-2], values[1:-1], values[2:]]), axis=0)
        out[0] = np.median(values[:3], axis=0)
        out[-1] = np.median(values[-3:], axis=0)
    return out


def fill_gaps(values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Channels (F, C) with the unknown frames filled: linear between known frames, held
    at the ends; all zero (neutral) when nothing is known. ``known`` is per frame (F,) or
    per frame and channel (F, C)."""
    out = np.zeros_like(values, dtype=float)
    known = np.broadcast_to(np.asarray(known, bool).reshape(len(values), -1), values.shape)
    frames = np.arange(len(values))
    for c in range(values.shape[1]):
        idx = np.flatnonzero(known[:, c])
        if idx.size:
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
    phi, gamma = _zoh(fps, params.time_constant, params.damping)
    y = np.empty_like(x)
    # State: value and rate per channel, at rest on the first sample. Each frame's value
    # is taken as held since the frame before, so the output answers in the same frame.
    pos, vel = x[0].copy(), np.zeros_like(x[0])
    for i in range(len(x)):
        pos, vel = (
            phi[0, 0] * pos + phi[0, 1] * vel + gamma[0] * x[i],
            phi[1, 0] * pos + phi[1, 1] * vel + gamma[1] * x[i],
        )
        y[i] = pos
    return y


class StreamFilter:
    """The second-order filter of filter_channels one frame at a time, for live streams
    (no median of three: it would cost a frame of latency)."""

    def __init__(self, fps: float, params: DynamicsParams = DynamicsParams()):
        self.params = params
        self._phi, self._gamma = (
            _zoh(fps, params.time_constant, params.damping) if params.time_constant > 0 else (None, None)
        )
        self._pos = self._vel = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, float)
        if self._phi is None:
            return x.copy()
        if self._pos is None:  # at rest on the first value
            self._pos, self._vel = x.copy(), np.zeros_like(x)
        phi, gamma = self._phi, self._gamma
        self._pos, self._vel = (
            phi[0, 0] * self._pos + phi[0, 1] * self._vel + gamma[0] * x,
            phi[1, 0] * self._pos + phi[1, 1] * self._vel + gamma[1] * x,
        )
        return self._pos.copy()

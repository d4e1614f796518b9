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
from typing import TYPE_CHECKING

import numpy as np

from ..names import POINT_NAMES

if TYPE_CHECKING:
    from ..analysis.tracker import FrameResult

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


class PointSmoother:
    """Tukey's 3H smoother on a track's points and contours, two frames late: per
    coordinate, a centred median of three frames (a frame the chain misread, a mouth that
    flipped to another hypothesis for one frame) and then the Hanning weights 1/4, 1/2, 1/4
    (the jitter of a frame's snakes). Only over runs of consecutive tracked frames: a lost
    frame or a gap ends a run, and a run's first and last frames keep their own values.

    ``push(item, result)`` takes each frame in order (``item`` rides along: the frame's
    picture) and returns the (item, result) pairs now done, their points and contours
    replaced by the smoothed ones; ``finish()`` returns the rest. On the dev clips (feedback
    loop on): the clips' median error 5.43 -> 5.26 % of the mouth width, their frames' 90th
    percentile 11.7 -> 10.9, frames beyond 15 % 6.1 -> 4.0 % (see TUNING.md)."""

    def __init__(self):
        #: [item, result, values (None: no points), median of three (once known)]: the two
        #: frames returned last, then those still waiting.
        self._frames: list[list] = []
        self._waiting = 0

    @staticmethod
    def _values(result: FrameResult) -> np.ndarray | None:
        if not result.tracked or not result.points:
            return None
        parts = [np.asarray([result.points[n] for n in POINT_NAMES], float).ravel()]
        for contour in (result.outer, result.inner):
            if contour is not None:
                parts.append(np.asarray(contour, float).ravel())
        return np.concatenate(parts)

    def push(self, item, result: FrameResult) -> list:
        self._frames.append([item, result, self._values(result), None])
        self._waiting += 1
        out = []
        while self._waiting >= 3:  # the oldest waiting frame has the two after it
            out.append(self._release())
        return out

    def finish(self) -> list:
        return [self._release() for _ in range(self._waiting)]

    def _in_run(self, k: int) -> bool:
        """Whether frame k and both its neighbours are consecutive tracked frames of one shape."""
        if not 0 < k < len(self._frames) - 1:
            return False
        (_, a, va, _), (_, b, vb, _), (_, c, vc, _) = self._frames[k - 1 : k + 2]
        if va is None or vb is None or vc is None or not va.shape == vb.shape == vc.shape:
            return False
        return b.frame - a.frame == 1 and c.frame - b.frame == 1

    def _median(self, k: int) -> np.ndarray:
        """Frame k's median of three (computed once), or its own values at a run's end."""
        entry = self._frames[k]
        if entry[3] is None:
            if not self._in_run(k):
                return entry[2]
            entry[3] = np.median(np.stack([f[2] for f in self._frames[k - 1 : k + 2]]), axis=0)
        return entry[3]

    def _release(self):
        k = len(self._frames) - self._waiting
        item, result = self._frames[k][:2]
        if self._in_run(k):
            self._apply(
                result, 0.25 * self._median(k - 1) + 0.5 * self._median(k) + 0.25 * self._median(k + 1)
            )
        self._waiting -= 1
        del self._frames[: max(0, k - 1)]  # the next release reads this frame and the one before
        return item, result

    @staticmethod
    def _apply(result: FrameResult, values: np.ndarray) -> None:
        points = values[: 2 * len(POINT_NAMES)].reshape(-1, 2)
        result.points = {n: (float(x), float(y)) for n, (x, y) in zip(POINT_NAMES, points, strict=True)}
        offset = 2 * len(POINT_NAMES)
        for attr in ("outer", "inner"):
            contour = getattr(result, attr)
            if contour is not None:
                size = np.asarray(contour).size
                setattr(
                    result,
                    attr,
                    values[offset : offset + size].reshape(-1, 2).astype(np.asarray(contour).dtype),
                )
                offset += size

"""Accuracy measures: the signed offsets read in the mouth's own frame, whatever its tilt."""

import math

import numpy as np
import pytest

from liptrack.bench.metrics import is_closed, mouth_state_misses, opening, point_errors, signed_offsets
from liptrack.names import POINT_NAMES


def _mouth(tilt_deg: float, opening: float, centre=(200.0, 150.0), width=80.0):
    """The six points of a mouth ``width`` wide, turned by ``tilt_deg``, its inner lips
    ``opening`` (a share of the width) apart; and the map from mouth coordinates (along, down;
    shares of the width) to the image."""
    t = math.radians(tilt_deg)
    along, down = np.array([math.cos(t), math.sin(t)]), np.array([-math.sin(t), math.cos(t)])

    def at(u, v):
        return tuple(np.asarray(centre) + width * (u * along + v * down))

    shape = {
        "corner_left": (-0.5, 0.0),
        "corner_right": (0.5, 0.0),
        "outer_upper": (0.0, -0.15),
        "outer_lower": (0.0, 0.2),
        "inner_upper": (0.0, -0.5 * opening),
        "inner_lower": (0.0, 0.5 * opening),
    }
    return {n: at(*uv) for n, uv in shape.items()}, at


@pytest.mark.parametrize("tilt", [0.0, 25.0, -40.0])
def test_offsets_read_outward_and_down_in_the_mouths_frame(tilt):
    truth, at = _mouth(tilt, 0.02)
    found = dict(truth)
    found["corner_left"] = at(-0.53, 0.02)  # 3 % further out, 2 % lower
    found["corner_right"] = at(0.49, -0.01)  # 1 % further in, 1 % higher
    found["outer_lower"] = at(0.04, 0.17)  # 4 % toward the right corner, 3 % higher
    offsets = signed_offsets(found, truth)
    assert offsets["corner_left"] == pytest.approx((3.0, 2.0), abs=1e-9)
    assert offsets["corner_right"] == pytest.approx((-1.0, -1.0), abs=1e-9)
    assert offsets["outer_lower"] == pytest.approx((4.0, -3.0), abs=1e-9)
    assert offsets["outer_upper"] == pytest.approx((0.0, 0.0), abs=1e-9)
    # The offsets are the errors' components: their lengths are point_errors.
    errors = point_errors(found, truth)
    for name in POINT_NAMES:
        assert math.hypot(*offsets[name]) == pytest.approx(errors[name], rel=1e-9)


def test_a_mouth_is_closed_when_its_inner_lips_nearly_meet():
    assert is_closed(_mouth(30.0, 0.02)[0])
    assert not is_closed(_mouth(30.0, 0.12)[0])


@pytest.mark.parametrize("tilt", [0.0, 35.0])
def test_the_opening_is_read_across_the_true_mouth(tilt):
    truth, at = _mouth(tilt, 0.02)
    found = dict(truth)
    # Inner lips 20 % of the width apart across the mouth and slid 30 % along it: the slide
    # opens nothing.
    found["inner_upper"], found["inner_lower"] = at(0.3, -0.1), at(0.0, 0.1)
    assert opening(truth, truth) == pytest.approx(2.0, abs=1e-9)
    assert opening(found, truth) == pytest.approx(20.0, abs=1e-9)


def test_mouths_shown_in_the_wrong_state_are_counted_by_the_true_state():
    # (tracked, true) openings, % of the mouth width: three closed mouths (one shown open, one
    # opened by less than SHOWN_OPEN), three open ones (one shown closed), one in between,
    # one lost.
    openings = [(13.0, 1.0), (9.0, 2.0), (0.0, 0.0), (30.0, 25.0), (3.0, 20.0), (16.0, 15.0), (2.0, 8.0)]
    openings.append((float("nan"), 0.0))
    misses = mouth_state_misses(np.array(openings))
    assert misses["closed"] == 3 and misses["shown_open"] == pytest.approx(1 / 3)
    assert misses["open"] == 3 and misses["shown_closed"] == pytest.approx(1 / 3)
    assert mouth_state_misses(np.empty((0, 2))) == {
        "closed": 0,
        "shown_open": 0.0,
        "open": 0,
        "shown_closed": 0.0,
    }

"""One home for the names the track file, the loop and every layer share: the control points,
the frames' statuses and the loop's actions. Each is an enum (for code that wants one:
``Point.CORNER_LEFT``) and a tuple of its plain strings (what the files hold)."""

from enum import StrEnum


class Point(StrEnum):
    """The six control points, in the order of the track file. Image left and right: the
    subject's right corner is ``corner_left`` in non-mirrored footage."""

    CORNER_LEFT = "corner_left"
    CORNER_RIGHT = "corner_right"
    OUTER_UPPER = "outer_upper"
    OUTER_LOWER = "outer_lower"
    INNER_UPPER = "inner_upper"
    INNER_LOWER = "inner_lower"


class Status(StrEnum):
    """A frame's status in the track file."""

    TRACKED = "tracked"  # the chain found the mouth
    CORRECTED = "corrected"  # ... and the feedback loop mended some of its points
    LOST = "lost"  # no mouth (its reason says why)


class Action(StrEnum):
    """What the feedback loop did with a point: left it, found it again in a zoomed region,
    put the model's there, or held it where the neighbouring frames had it (no lip evidence:
    hidden)."""

    KEPT = "kept"
    RESEGMENTED = "resegmented"
    REPLACED = "replaced"
    OCCLUDED = "occluded"


POINT_NAMES: tuple[str, ...] = tuple(p.value for p in Point)
#: The paper's four control points (left and right corners, upper and lower lip).
PAPER_POINTS: tuple[str, ...] = POINT_NAMES[:4]
#: Frame statuses that carry points.
TRACKED: tuple[str, ...] = (Status.TRACKED.value, Status.CORRECTED.value)
ACTIONS: tuple[str, ...] = tuple(a.value for a in Action)

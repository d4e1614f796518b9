"""Lip corners along the dark line between the lips, on constructed luminance maps."""

import numpy as np

from liptrack.corners import refine_corners


def side_lit_mouth():
    """A closed mouth under side light: the skin left of it in shade (70), right of it
    lit (180); the line where the lips meet (15) runs from x = 22 to x = 78 on rows 30
    and 31, while the lip map stopped short of the corners, at x = 30 and x = 70."""
    lum = np.full((60, 100), 180.0, np.float32)
    lum[:, :50] = 70.0
    lum[25:37, 30:71] = 120.0  # the lips
    lum[30:32, 22:79] = 15.0  # the line between them, out to the corners
    return lum, (30, 25, 70, 36), (30.0, 30.5), (70.0, 30.5)


def test_each_corner_follows_the_line_against_its_own_sides_skin():
    lum, box, left, right = side_lit_mouth()
    new_left, new_right = refine_corners(lum, box, left, right, (70.0, 180.0))
    assert abs(new_left[0] - 22) <= 1 and abs(new_left[1] - 30.5) <= 0.5
    assert abs(new_right[0] - 78) <= 1 and abs(new_right[1] - 30.5) <= 0.5


def test_against_the_mean_skin_the_corner_runs_into_the_shaded_cheek():
    """What the per-side skin avoids: against the mean of both sides (125) the shaded
    skin counts as dark, and the left corner runs on past the line's end into it."""
    lum, box, left, right = side_lit_mouth()
    new_left, _ = refine_corners(lum, box, left, right, (125.0, 125.0))
    assert new_left[0] <= 20


def test_no_line_leaves_the_corners_where_they_were():
    lum = np.full((60, 100), 150.0, np.float32)
    lum[25:36, 30:71] = 140.0  # faint lips, no dark line
    assert refine_corners(lum, (30, 25, 70, 35), (30.0, 30.0), (70.0, 30.0), (150.0, 150.0)) == (
        (30.0, 30.0),
        (70.0, 30.0),
    )

"""Lip corners along the dark line between the lips, on constructed luminance maps."""

import numpy as np

from liptrack.analysis.corners import CornerParams, refine_corners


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


def smiling_corner(pocket: float):
    """A closed mouth whose dark line (15) ends at x = 70, where the lip map ends too; beyond
    it, on the lit side (skin 180), a faint valley (165, two rows) runs on to x = 76 and, for
    a smile's corner, ends in a shadow pocket of luminance ``pocket`` at x = 77-78."""
    lum = np.full((60, 100), 180.0, np.float32)
    lum[25:37, 30:71] = 120.0  # the lips
    lum[30:32, 30:71] = 15.0  # the line between them, as far as the lip map
    lum[30:32, 71:77] = 165.0  # the faint valley beyond
    lum[30:32, 77:79] = pocket
    return lum, (30, 25, 70, 36), (30.0, 30.5), (70.0, 30.5)


def test_a_shadow_pocket_at_the_end_of_a_faint_valley_is_the_corner():
    lum, box, left, right = smiling_corner(pocket=110.0)
    new_left, new_right = refine_corners(lum, box, left, right, (180.0, 180.0))
    assert abs(new_right[0] - 78) <= 1 and abs(new_right[1] - 30.5) <= 1
    assert new_left == (30.0, 30.5)  # the left side has no valley: unchanged


def test_a_faint_valley_without_a_pocket_moves_no_corner():
    """A crease that fades out (or a pocket hardly darker than the corner) is no corner."""
    for pocket in (165.0, 150.0):
        lum, box, left, right = smiling_corner(pocket)
        assert refine_corners(lum, box, left, right, (180.0, 180.0))[1] == (70.0, 30.5)


def test_a_shaded_cheek_is_no_pocket():
    """Skin that darkens outward without a valley (side light) stops no corner walk in it."""
    lum, box, left, right = smiling_corner(pocket=165.0)
    lum[:, 72:] = np.linspace(170.0, 60.0, 28, dtype=np.float32)[None, :]
    assert refine_corners(lum, box, left, right, (180.0, 180.0))[1] == (70.0, 30.5)


def corner_into_a_fold():
    """A closed mouth whose dark line (15) ends where the lip map does, at x = 70, and runs on
    down a fold of the cheek (an aged face's marionette line), one row lower each column."""
    lum = np.full((60, 100), 180.0, np.float32)
    lum[25:37, 30:71] = 120.0  # the lips
    lum[30:32, 30:71] = 15.0  # the line between them
    for i, x in enumerate(range(71, 91)):
        lum[31 + i : 33 + i, x] = 15.0  # the fold, falling 45 degrees
    return lum, (30, 20, 70, 50), (30.0, 30.5), (70.0, 30.5)  # a box that reaches the fold


def test_the_walk_stops_where_the_line_turns_down_a_fold():
    """The walk stops within a row's slack and 0.8 rows a column of where it began; without
    the limit it runs down the fold as far as it may reach (a quarter of the box's width)."""
    lum, box, left, right = corner_into_a_fold()
    _, corner = refine_corners(lum, box, left, right, (180.0, 180.0))
    assert corner[0] <= 77 and corner[1] <= 38
    _, down = refine_corners(lum, box, left, right, (180.0, 180.0), params=CornerParams(max_slope=np.inf))
    assert down[0] >= 80 and down[1] >= 40


def test_the_corners_are_reported_inside_and_below_the_line_s_end_at_any_tilt():
    from liptrack.analysis.corners import reported_corners

    params = CornerParams(reported_inward=0.01, reported_down=0.02)
    turn = np.deg2rad(30.0)
    along, down = np.array([np.cos(turn), np.sin(turn)]), np.array([-np.sin(turn), np.cos(turn)])
    left, right = np.array([50.0, 60.0]), np.array([50.0, 60.0]) + 100.0 * along
    points = {"corner_left": tuple(left), "corner_right": tuple(right), "outer_upper": (90.0, 70.0)}
    moved = reported_corners(points, params)
    np.testing.assert_allclose(moved["corner_left"], left + 1.0 * along + 2.0 * down)
    np.testing.assert_allclose(moved["corner_right"], right - 1.0 * along + 2.0 * down)
    assert moved["outer_upper"] == (90.0, 70.0) and points["corner_left"] == tuple(left)
    same = {"corner_left": (5.0, 5.0), "corner_right": (5.0, 5.0)}
    assert reported_corners(same, params) == same  # no mouth width: nothing to move by

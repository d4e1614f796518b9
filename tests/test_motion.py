"""Lucas-Kanade's grey windows: halved for large faces, with exact maps to frame pixels, and
the tracker on HD footage giving the points it gives at the footage's own size."""

import cv2
import numpy as np
import pytest

from liptrack.analysis.motion import MOTION, GreyWindow, halvings
from liptrack.analysis.tracker import Tracker
from liptrack.io.footage import open_footage
from liptrack.names import POINT_NAMES

TRACKING_FACE_WIDTH = MOTION.tracking_face_width


def test_faces_are_halved_down_to_the_tracking_width_and_no_further():
    # The dev clips' faces (YuNet's boxes of 106-198 pixels) are tracked at full size; HD faces
    # are halved while they stay at least TRACKING_FACE_WIDTH wide.
    assert [halvings(w) for w in (60, 106, 198, 229)] == [0, 0, 0, 0]
    assert [halvings(w) for w in (230, 400, 700, 1300)] == [1, 1, 2, 3]
    for w in (230, 400, 700, 1300):
        assert TRACKING_FACE_WIDTH <= w / 2 ** halvings(w) < 2 * TRACKING_FACE_WIDTH


@pytest.mark.parametrize("times", [0, 1, 2])
def test_a_halved_window_maps_points_to_frame_pixels_exactly(times):
    """A bright spot drawn at a sub-pixel place of the frame: its centroid in the halved grey
    window, mapped back, is that place; the maps are each other's inverse."""
    frame = np.zeros((200, 240, 3), np.uint8)
    spot = (131.3, 87.6)
    ys, xs = np.mgrid[0:200, 0:240]
    blob = 250 * np.exp(-((xs - spot[0]) ** 2 + (ys - spot[1]) ** 2) / (2 * 6.0**2))
    frame[...] = blob[..., None].astype(np.uint8)
    window = GreyWindow(frame, (37, 21, 230, 190), times)
    grey = window.grey.astype(float)
    gy, gx = np.mgrid[0 : grey.shape[0], 0 : grey.shape[1]]
    centroid = np.array([(gx * grey).sum(), (gy * grey).sum()]) / grey.sum()
    np.testing.assert_allclose(window.to_frame(centroid[None])[0], spot, atol=0.15)
    points = np.array([[40.0, 30.0], [200.5, 150.25]], np.float32)
    np.testing.assert_allclose(window.to_frame(window.of_frame(points)), points, atol=1e-4)


def test_an_odd_window_is_trimmed_to_even_sides_before_halving():
    """OpenCV halves even sides with its fast 2 x 2 mean: the window's far sides are trimmed
    so every halving is exact (a halved pixel is the mean of four)."""
    frame = np.random.default_rng(0).integers(0, 256, (120, 160, 3), dtype=np.uint8)
    window = GreyWindow(frame, (3, 5, 104, 92), 2)
    x0, y0, x1, y1 = window.window
    assert (x0, y0) == (3, 5) and (x1 - x0) % 4 == 0 and (y1 - y0) % 4 == 0 and x1 <= 104 and y1 <= 92
    grey = cv2.cvtColor(frame[y0:y1, x0:x1], cv2.COLOR_BGR2GRAY).astype(float)
    means = grey.reshape((y1 - y0) // 4, 4, (x1 - x0) // 4, 4).mean(axis=(1, 3))
    assert np.abs(window.grey - means).max() <= 1.0  # rounding at each halving


def test_hd_footage_is_tracked_as_at_its_own_size(carphone):
    """The carphone clip enlarged seven times (1232 x 1008, a face of 340 pixels, so halved grey
    windows for both Lucas-Kanade trackers): every frame is tracked, and the points lie where
    the clip's own track puts them, scaled, within a few per cent of the mouth's width."""
    frames = list(open_footage(carphone))[:40]
    small, large = Tracker(), Tracker()
    distances = []
    for f in frames:
        a = small.track(f.image, f.index)
        b = large.track(cv2.resize(f.image, None, fx=7, fy=7, interpolation=cv2.INTER_CUBIC), f.index)
        assert a.tracked and b.tracked, (f.index, a.reason, b.reason)
        pa = np.array([a.points[n] for n in POINT_NAMES]) * 7 + 3.0  # pixel centres, enlarged
        pb = np.array([b.points[n] for n in POINT_NAMES])
        width = np.hypot(*(pa[1] - pa[0]))
        distances.append(np.hypot(*(pb - pa).T) / width)
    assert halvings(b.face[2]) == 1  # both trackers' grey windows are halved for such a face
    assert float(np.median(distances)) < 0.04, np.median(distances)

"""Footage in: a video's frames decoded ahead by a thread of their own are the decoder's
frames, in order; a failure arrives in its place; stopping early stops the thread."""

import threading
import time

import cv2
import numpy as np
import pytest

from liptrack.io.footage import open_footage, read_ahead


def _threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "liptrack-read-ahead"]


def test_frames_read_ahead_are_the_decoder_s_in_order(carphone):
    capture = cv2.VideoCapture(str(carphone))
    decoded = []
    while True:
        ok, image = capture.read()
        if not ok:
            break
        decoded.append(image)
    frames = list(open_footage(carphone))
    assert [f.index for f in frames] == list(range(len(decoded)))
    assert all(np.array_equal(f.image, d) for f, d in zip(frames, decoded, strict=True))
    assert not _threads()


def test_stopping_early_stops_the_reading_thread_and_releases_the_video(carphone):
    frames = iter(open_footage(carphone))
    first = [next(frames) for _ in range(3)]
    assert [f.index for f in first] == [0, 1, 2]
    assert _threads()  # decoding ahead of the caller
    frames.close()
    assert not _threads()


def test_a_failure_of_the_source_is_raised_in_its_place():
    closed = []

    def source():
        try:
            yield 1
            yield 2
            raise ValueError("frame 2 cannot be decoded")
        finally:
            closed.append(True)

    got = []
    with pytest.raises(ValueError, match="frame 2"):
        for item in read_ahead(source(), 2):
            got.append(item)
    assert got == [1, 2] and closed == [True]
    assert not _threads()


def test_a_slow_caller_does_not_make_the_source_run_away():
    """At most ``depth`` items wait (and the one being made): a long video is not decoded
    into memory while the chain works."""
    made = []

    def source():
        for i in range(100):
            made.append(i)
            yield i

    items = read_ahead(source(), 3)
    assert next(items) == 0
    time.sleep(0.2)
    assert len(made) <= 1 + 3 + 1
    items.close()
    assert len(made) < 100 and not _threads()

"""The chain's loops (liptrack/analysis/kernels.py) give the same track interpreted and compiled, so a
photo (interpreted) and a clip (compiled) are tracked by one chain."""

from __future__ import annotations

import json
import subprocess
import sys

from liptrack.analysis import kernels

SAME_TRACK = """
import json, sys
from liptrack.analysis import kernels
from liptrack.io.footage import open_footage
from liptrack.analysis.tracker import Tracker, compile_loops

from liptrack.loop.feedback import FeedbackLoop

def track():
    tracker = Tracker(fps=25.0)
    frames = [f for f in open_footage(sys.argv[1]) if f.index < 40]
    results = [tracker.track(f.image, f.index, f.time) for f in frames]
    chain = [r.to_json() for r in results]
    loop = FeedbackLoop(frames[0].image.shape[1], frames[0].image.shape[0])
    checked = []
    for f, r in zip(frames, results):
        checked += [done.to_json() for _, done in loop.push(f.image, r)]
    checked += [done.to_json() for _, done in loop.finish()]
    return chain, checked

assert not kernels.compiled()
plain, plain_checked = track()
compile_loops()
assert kernels.compiled()
chain, checked = track()
print(json.dumps({"same": plain == chain, "same_checked": plain_checked == checked, "frames": len(plain),
                  "tracked": sum(f["status"] != "lost" for f in plain),
                  "checked": sum(f.get("feedback") is not None for f in checked)}))
"""


def test_interpreted_and_compiled_loops_track_the_same(carphone):
    """40 carphone frames (first sight, then tracking) and the feedback loop's check of
    them, each loop interpreted and then compiled in one fresh process: the same JSON, to
    the last digit."""
    out = subprocess.run([sys.executable, "-c", SAME_TRACK, str(carphone)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["frames"] == 40 and result["tracked"] >= 35
    assert result["checked"] >= 20  # the loop checked frames, after its neutral
    assert result["same"] and result["same_checked"]


def test_short_jobs_run_interpreted_and_long_ones_compiled():
    assert not kernels.worth_compiling(1) and not kernels.worth_compiling(2)
    assert kernels.worth_compiling(kernels.COMPILE_FROM_FRAMES) and kernels.worth_compiling(None)


def test_a_photo_is_tracked_without_loading_numba(carphone, tmp_path):
    """One picture: numba is never imported (its start is most of a photo's time)."""
    import cv2

    video = cv2.VideoCapture(str(carphone))
    ok, image = video.read()
    assert ok
    cv2.imwrite(str(tmp_path / "face.png"), image)
    script = (
        "import sys; from liptrack.app.cli import main;"
        "code = main(['track', sys.argv[1], '-o', sys.argv[2], '-q']);"
        "print(code, 'numba' in sys.modules, 'pxr' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path / "face.png"), str(tmp_path / "t.json")],
        capture_output=True,
        text=True,
    )
    assert out.stdout.split() == ["0", "False", "False"], out.stderr[-2000:]

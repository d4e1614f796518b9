"""Hostile input through the command line: each case ends in one line on stderr naming the
problem, the right exit status (1: bad input, 2: bad arguments), no traceback, no hang, and
no file created or changed (issue 20). The cases fail before any tracking, so they are fast.
The cases and their work folder: liptrack.bench.hostile (scripts/benchmark_hostile.py runs
them as processes, with the cases that need a whole run)."""

from __future__ import annotations

import json
import os

import pytest

from liptrack.app.cli import main
from liptrack.bench.hostile import CASES, VALID_TRACK, build_workdir, snapshot


@pytest.fixture
def workdir(tmp_path, carphone, monkeypatch):
    build_workdir(tmp_path, carphone)
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.mark.parametrize("args, status, message", CASES, ids=[" ".join(c[0]) for c in CASES])
def test_hostile_input_fails_in_one_line_and_touches_nothing(workdir, capsys, args, status, message):
    before = snapshot(workdir)
    assert main(args) == status
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("liptrack: ") and message in lines[0], lines
    assert "Traceback" not in err
    assert snapshot(workdir) == before  # nothing created, nothing changed


def test_at_least_sixty_cases():
    assert len(CASES) >= 60


def test_asked_for_outputs_that_cannot_be_made_exit_1(workdir, capsys):
    """A neutral range with no tracked frame: no FAPs, so no animation. The command says which
    outputs it could not make and why, and exits 1 (the track it could make is written)."""
    assert main(["bake", "in.mp4", "--calibration", "500:600", "-q"]) == 1
    err = capsys.readouterr().err
    assert "in.usdc not written: no FAPs" in err and not (workdir / "in.usdc").exists()
    assert main(["track", "in.mp4", "--calibration", "500:600", "--fap", "x.fap", "-q"]) == 1
    err = capsys.readouterr().err
    assert "x.fap not written" in err and not (workdir / "x.fap").exists()
    assert (workdir / "in.track.json").exists()


def _mutations(data: bytes, rng, count: int) -> list[bytes]:
    """``count`` damaged copies of ``data``: bytes flipped, cut short, runs repeated, digits
    swapped for letters and huge numbers."""
    out = []
    for _ in range(count):
        b = bytearray(data)
        kind = rng.integers(5)
        if kind == 0:
            for _ in range(int(rng.integers(1, 8))):
                b[rng.integers(len(b))] = int(rng.integers(256))
        elif kind == 1:
            b = b[: rng.integers(len(b))]
        elif kind == 2:
            i = int(rng.integers(len(b)))
            b[i:i] = b[i : i + int(rng.integers(1, 40))] * int(rng.integers(1, 50))
        elif kind == 3:
            digits = [i for i, c in enumerate(b) if chr(c).isdigit()]
            for i in rng.choice(digits, size=min(5, len(digits)), replace=False):
                b[i] = ord("x")
        else:
            i = int(rng.integers(len(b)))
            b[i:i] = b"99999999999999999999999"
        out.append(bytes(b))
    return out


def test_the_fap_and_track_readers_refuse_damage_with_their_own_error(tmp_path):
    """Fuzz (seeded): damaged .fap and track files are read or refused with FapFileError /
    TrackFileError, never another exception."""
    import numpy as np

    from liptrack.io.fapfile import FapFileError, FapStream, read_fap, write_fap
    from liptrack.io.trackfile import TrackFileError, read_track

    rng = np.random.default_rng(3)
    mask = np.zeros(68, bool)
    mask[[2, 3, 4, 50, 51, 52, 53]] = True
    stream = FapStream("fuzz", 25.0, mask, rng.integers(-500, 500, (20, 68)).astype(np.int32))
    write_fap(tmp_path / "ok.fap", stream)
    (tmp_path / "ok.json").write_text(json.dumps(VALID_TRACK))
    for reader, error, source in (
        (read_fap, FapFileError, tmp_path / "ok.fap"),
        (read_track, TrackFileError, tmp_path / "ok.json"),
    ):
        reader(source)  # the undamaged one reads
        refused = 0
        for k, data in enumerate(_mutations(source.read_bytes(), rng, 400)):
            damaged = tmp_path / f"damaged{k}{source.suffix}"
            damaged.write_bytes(data)
            try:
                reader(damaged)
            except error:
                refused += 1
        assert refused > 100, (reader.__name__, refused)


@pytest.mark.parametrize("delay", [0.3, 2.5])
def test_sigterm_leaves_complete_outputs_and_no_temporary(workdir, delay):
    """SIGTERM during set-up or during tracking: exit 130 with one line (or a finished run if
    it was quicker), never a traceback; the outputs that exist are complete, and no hidden
    temporary file stays behind."""
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "liptrack", "track", "in.mp4", "--overlay", "ov.mp4", "-o", "s.json", "-q"],
        cwd=workdir,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(delay)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    # Killed outright (-15) only while Python is still importing, before any file is opened.
    assert proc.returncode in (0, 130, -signal.SIGTERM), err
    assert "Traceback" not in err
    if proc.returncode == -signal.SIGTERM:
        assert not (workdir / "s.json").exists() and not (workdir / "ov.mp4").exists()
    if proc.returncode == 130:
        assert err.strip().splitlines()[-1].startswith("liptrack: cancelled"), err
    assert not [p for p in os.listdir(workdir) if ".part" in p]
    if (workdir / "s.json").exists():
        json.loads((workdir / "s.json").read_text())  # complete


def test_a_rig_without_feature_points_is_baked_without_the_loop(workdir, capsys):
    """The loop's model is made of the rig's MPEG-4 feature points; a rig without them (no
    liptrack customData) still gets its keys animated, the loop off with a warning saying why."""
    assert main(["bake", "in.mp4", "--rig", "head_nocd.usda", "--out", "o.usdc", "-q"]) == 0
    err = capsys.readouterr().err
    assert "no feedback loop" in err and "no MPEG-4 feature point 8.4" in err and "Traceback" not in err
    assert (workdir / "o.usdc").exists()


def test_a_damaged_video_is_reported_not_silently_shorter(workdir, capsys):
    """A video cut short (its header announces 120 frames, 71 decode): the run says so."""
    import cv2

    capture = cv2.VideoCapture("in.mp4")
    writer = cv2.VideoWriter("m.avi", cv2.VideoWriter_fourcc(*"MJPG"), 25, (176, 144))
    while True:
        ok, image = capture.read()
        if not ok:
            break
        writer.write(image)
    writer.release()
    data = (workdir / "m.avi").read_bytes()
    (workdir / "cut.avi").write_bytes(data[: int(len(data) * 0.6)])
    assert main(["track", "cut.avi", "-q", "--no-feedback", "-o", "cut.json"]) == 0
    err = capsys.readouterr().err
    assert "frames the video announces could be decoded (damaged?)" in err
    assert main(["track", "m.avi", "-q", "--no-feedback", "-o", "m.json"]) == 0
    assert "damaged" not in capsys.readouterr().err


def test_usd_s_own_warnings_are_reported_in_liptrack_s_words(workdir):
    """A rig whose sublayer is missing: USD prints its diagnostic (C++ function, file, line)
    on the process's standard error; the user sees liptrack's line with USD's reason in it,
    once, and nothing of the raw text, whether the rig is then refused or baked."""
    import subprocess
    import sys

    from liptrack.model.rig import DEFAULT_RIG

    (workdir / "none.usda").write_text("#usda 1.0\n(\n    subLayers = [@missing.usda@]\n)\n")
    (workdir / "some.usda").write_text(
        f"#usda 1.0\n(\n    subLayers = [@missing.usda@, @{DEFAULT_RIG}@]\n)\n"
    )

    def bake(rig):
        command = [sys.executable, "-m", "liptrack", "bake", "in.mp4", "--rig", rig, "--out", "o.usdc", "-q"]
        return subprocess.run(command, cwd=workdir, capture_output=True, text=True, timeout=300)

    refused = bake("none.usda")
    assert refused.returncode == 1
    assert refused.stderr.splitlines() == [
        "liptrack: none.usda: the stage has no mesh (USD: Could not load sublayer @missing.usda@ "
        "of layer @none.usda@; skipping.)"
    ]
    baked = bake("some.usda")
    assert baked.returncode == 0, baked.stderr
    assert baked.stderr.splitlines()[0] == (
        "liptrack: warning: some.usda: USD: Could not load sublayer @missing.usda@ "
        "of layer @some.usda@; skipping."
    )
    assert "_ReportErrors" not in baked.stderr and "stage.cpp" not in baked.stderr


def test_the_track_goes_to_standard_output_with_a_dash(workdir):
    """`-o -` writes the track on standard output (for a pipe) and no file; messages stay on stderr."""
    import subprocess
    import sys

    before = snapshot(workdir)
    done = subprocess.run(
        [sys.executable, "-m", "liptrack", "track", "in.mp4", "-o", "-", "-q", "--no-feedback"],
        cwd=workdir,
        capture_output=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    assert doc["format"] == "liptrack.track/1" and len(doc["frames"]) == 120
    assert b"frames tracked" in done.stderr
    assert snapshot(workdir) == before


def test_the_faps_and_a_recalibrated_track_go_to_standard_output_with_a_dash(workdir, tmp_path_factory):
    """`--fap -` (track, calibrate) and `calibrate -o -` write on standard output and no
    file; two outputs cannot both be standard output."""
    import subprocess
    import sys

    from liptrack.io.fapfile import read_fap

    tmp_path = tmp_path_factory.mktemp("elsewhere")  # not the working folder

    def run(*args):
        command = [sys.executable, "-m", "liptrack", *args]
        return subprocess.run(command, cwd=workdir, capture_output=True, timeout=300)

    done = run("track", "in.mp4", "-o", "t.json", "--fap", "-", "-q", "--no-feedback")
    assert done.returncode == 0, done.stderr
    (tmp_path / "out.fap").write_bytes(done.stdout)
    assert read_fap(tmp_path / "out.fap").frame_count == 120
    assert not list(workdir.glob("*.fap")) and not (workdir / "-").exists()
    before = snapshot(workdir)
    done = run("calibrate", "t.json", "--calibration", "0:5", "-o", "-")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["calibration"]["frames"] == [0, 5]
    done = run("calibrate", "t.json", "--fap", "-", "-o", str(tmp_path / "re.json"))
    assert done.returncode == 0 and done.stdout.startswith(b"2.1 ")
    for args in (
        ("track", "in.mp4", "-o", "-", "--fap", "-"),
        ("calibrate", "t.json", "-o", "-", "--fap", "-"),
    ):
        done = run(*args)
        assert done.returncode == 2 and b"cannot both be standard output" in done.stderr
    assert snapshot(workdir) == before  # the track not recalibrated in place, no file beside it


def test_an_overlay_on_a_full_disk_is_no_silent_success(workdir, tmp_path_factory, capsys):
    """OpenCV's video writer says nothing when the disk fills; the run reads the file back
    and exits 1 naming it, leaving no file there. (Needs a small tmpfs: root.)"""
    import subprocess

    small = tmp_path_factory.mktemp("small")
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=100k", "tmpfs", str(small)], capture_output=True
    )
    if mounted.returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (not root)")
    try:
        code = main(["track", "in.mp4", "--overlay", str(small / "ov.mp4"), "-q", "--no-feedback"])
        err = capsys.readouterr().err
        assert code == 1 and "ov.mp4: not written" in err, err
        assert os.listdir(small) == []  # nothing left: no file, no temporary
        assert (workdir / "in.track.json").exists()  # the track it could write is there
    finally:
        subprocess.run(["umount", str(small)], capture_output=True)


def test_every_user_facing_error_is_a_liptrack_error():
    """One family: the command line and the Blender extension catch LiptrackError (not
    ValueError, which would turn a bug into a one-line message)."""
    from liptrack.app.batch import BatchError
    from liptrack.app.cli import UsageError
    from liptrack.app.live import LinkError
    from liptrack.atomic import OutputError
    from liptrack.errors import AnalysisError, LiptrackError
    from liptrack.io.fapfile import FapFileError
    from liptrack.io.footage import FootageError
    from liptrack.io.trackfile import TrackFileError
    from liptrack.model.calibration import CalibrationError
    from liptrack.model.lipmodel import ModelError
    from liptrack.model.retarget import MappingError
    from liptrack.model.rig import RigError

    family = (BatchError, UsageError, LinkError, OutputError, FapFileError, FootageError, TrackFileError)
    family += (CalibrationError, ModelError, MappingError, RigError)
    assert all(issubclass(e, LiptrackError) and not issubclass(e, ValueError) for e in family)
    assert not issubclass(AnalysisError, (LiptrackError, ValueError))  # a lost frame, not the user's


def test_a_fifo_among_pictures_is_left_out_and_said(workdir, capsys):
    """A FIFO named like a picture in a folder of images would hang the decoder: it is left
    out, and the run says so."""
    os.mkfifo(workdir / "imgs" / "f001.png")
    assert main(["track", "imgs", "--stills", "-q"]) == 0
    err = capsys.readouterr().err
    assert "imgs: 1 entry left out, not regular files: f001.png" in err and "Traceback" not in err
    assert len(json.loads((workdir / "imgs.track.json").read_text())["frames"]) == 1


def test_a_picture_cut_short_is_tracked_with_the_decoder_s_words(workdir):
    """libjpeg decodes a JPEG cut in half (its lower half grey) and prints "Premature end of
    JPEG file" on the process's standard error, libpng "libpng error: Read Error" for a PNG
    it cannot decode: the run keeps the JPEG and says so in its own warning, refuses the PNG
    in one line with the decoder's words; nothing of the decoders' text reaches the terminal
    on its own (a process of its own: the decoders write on its file descriptor 2)."""
    import subprocess
    import sys

    import cv2

    cv2.imwrite(str(workdir / "face.jpg"), cv2.imread(str(workdir / "face.png")))
    data = (workdir / "face.jpg").read_bytes()
    (workdir / "cut.jpg").write_bytes(data[: len(data) // 2])

    def track(name):
        command = [sys.executable, "-m", "liptrack", "track", name, "-q", "-o", "out.json"]
        done = subprocess.run(command, cwd=workdir, capture_output=True, text=True, timeout=300)
        return done.returncode, [line for line in done.stderr.splitlines() if line.strip()]

    status, lines = track("cut.jpg")
    assert status == 0 and lines[-1] == (
        "liptrack: warning: 1 damaged picture (the decoder says): cut.jpg: Premature end of JPEG file"
    ), lines
    assert not [line for line in lines if line.startswith("Premature")], lines
    status, lines = track("cut.png")
    assert status == 1 and lines == [
        "liptrack: cut.png: not a readable image (corrupt or unsupported format: libpng error: Read Error)"
    ], lines


def test_a_stop_asked_for_while_native_code_runs_waits_for_it():
    """interrupts.deferred: SIGTERM inside the block (numba compiling through llvmlite, whose
    callbacks would print an exception raised in them and lose it) is taken at its end, as a
    KeyboardInterrupt; outside it, at once."""
    import os
    import signal

    from liptrack.app import interrupts

    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    interrupts.install()
    try:
        reached = False
        with pytest.raises(KeyboardInterrupt):
            with interrupts.deferred():
                os.kill(os.getpid(), signal.SIGTERM)
                for _ in range(1000):  # the handler runs between these bytecodes
                    pass
                reached = True
        assert reached
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):
                pass
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)

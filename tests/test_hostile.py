"""Hostile input through the command line: each case ends in one line on stderr naming the
problem, the right exit status (1: bad input, 2: bad arguments), no traceback, no hang, and
no file created or changed (issue 20). The cases fail before any tracking, so they are fast."""

from __future__ import annotations

import json
import os
import shutil

import pytest

from liptrack.app.cli import main

VALID_TRACK = {
    "format": "liptrack.track/1",
    "fps": 25.0,
    "frames": [
        {
            "frame": i,
            "status": "tracked",
            "points": {
                "corner_left": [150.0, 200.0],
                "corner_right": [200.0, 200.0],
                "outer_upper": [175.0, 192.0],
                "outer_lower": [175.0, 210.0],
                "inner_upper": [175.0, 200.0],
                "inner_lower": [175.0, 200.5],
            },
        }
        for i in range(5)
    ],
}


def _track(**change) -> dict:
    doc = json.loads(json.dumps(VALID_TRACK))
    for key, value in change.items():
        if key == "frame0":
            doc["frames"][0] = value
        else:
            doc[key] = value
    return doc


def _with_points(points) -> dict:
    frame = dict(VALID_TRACK["frames"][0])
    frame["points"] = points
    return frame


@pytest.fixture
def workdir(tmp_path, carphone, monkeypatch):
    """A folder with a clip, a picture, a folder of pictures, a FIFO and a few track files."""
    import cv2

    shutil.copy(carphone, tmp_path / "in.mp4")
    capture = cv2.VideoCapture(str(carphone))
    _, image = capture.read()
    cv2.imwrite(str(tmp_path / "face.png"), image)
    (tmp_path / "imgs").mkdir()
    cv2.imwrite(str(tmp_path / "imgs" / "f000.png"), image)
    os.mkfifo(tmp_path / "pipe")
    os.symlink("elsewhere.json", tmp_path / "link.json")
    (tmp_path / "t.json").write_text(json.dumps(VALID_TRACK))
    (tmp_path / "deep.json").write_text("[" * 100_000)
    mapping = {
        "format": "liptrack.mapping/1",
        "name": "x",
        "channels": {"jawOpen": {"faps": {"3": 0.001}, "gain": float("nan")}},
    }
    (tmp_path / "nan_gain.json").write_text(json.dumps(mapping))
    from liptrack.model.retarget import load_mapping, write_mapping

    write_mapping(tmp_path / "table.json", load_mapping("default"))
    bad_tracks = {
        "ints.json": _track(frames=[1, 2, 3]),
        "nopoints.json": _track(frame0={"frame": 0, "status": "tracked"}),
        "noframe.json": _track(frame0={"status": "tracked", "points": VALID_TRACK["frames"][0]["points"]}),
        "strframe.json": _track(frame0={**VALID_TRACK["frames"][0], "frame": "0"}),
        "strpoints.json": _track(
            frame0=_with_points({**VALID_TRACK["frames"][0]["points"], "corner_left": "a"})
        ),
        "3dpoints.json": _track(
            frame0=_with_points({**VALID_TRACK["frames"][0]["points"], "corner_left": [1, 2, 3]})
        ),
        "nanpoints.json": _track(
            frame0=_with_points({**VALID_TRACK["frames"][0]["points"], "corner_left": [float("nan"), 1]})
        ),
        "hugepoints.json": _track(
            frame0=_with_points({**VALID_TRACK["frames"][0]["points"], "corner_left": [1e308 * 10, 1]})
        ),
        "nanfps.json": _track(fps=float("nan")),
        "negfps.json": _track(fps=-1),
        "notrack.json": {"hello": 1},
    }
    for name, doc in bad_tracks.items():
        (tmp_path / name).write_text(json.dumps(doc))
    (tmp_path / "bad.usda").write_text("not usd\n")
    _damaged_rigs(tmp_path)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _damaged_rigs(folder):
    """The default head without liptrack's customData, and with a feature point past its mesh."""
    from pxr import Usd

    from liptrack.model.rig import DEFAULT_RIG

    for name in ("head_nocd.usda", "head_past.usda"):
        Usd.Stage.Open(str(DEFAULT_RIG)).Export(str(folder / name))
        stage = Usd.Stage.Open(str(folder / name))
        prim = next(p for p in stage.Traverse() if p.GetTypeName() == "Mesh")
        if name == "head_nocd.usda":
            prim.ClearCustomDataByKey("liptrack")
        else:
            data = dict(prim.GetCustomDataByKey("liptrack"))
            data["featurePoints"] = {**dict(data["featurePoints"]), "8.4": 10**7}
            prim.SetCustomDataByKey("liptrack", data)
        stage.GetRootLayer().Save()


def _snapshot(folder):
    out = {}
    for root, _, files in os.walk(folder):
        for name in files:
            path = os.path.join(root, name)
            info = os.lstat(path)
            out[path] = (info.st_size, info.st_mtime_ns, info.st_mode)
    return out


CASES = [
    # outputs that would destroy an input or a device
    (["track", "in.mp4", "-o", "in.mp4"], 1, "is an input of this run"),
    (["track", "in.mp4", "--overlay", "in.mp4"], 1, "is an input of this run"),
    (["track", "face.png", "--overlay", "face.png"], 1, "is an input of this run"),
    (["track", "face.png", "-o", "face.png"], 1, "is an input of this run"),
    (["track", "imgs", "--stills", "--fap", "imgs/f000.png"], 1, "is an input of this run"),
    (["track", "in.mp4", "--fap", "t.json", "-o", "t.json"], 1, "given twice"),
    (["calibrate", "t.json", "--fap", "t.json"], 1, "is an input of this run"),
    (["bake", "in.mp4", "--out", "x.usda", "--out", "x.rig.usdc"], 1, "rig sublayer of x.usda"),
    (["bake", "in.mp4", "--out", "in.mp4.usdc", "--overlay", "in.mp4"], 1, "is an input of this run"),
    (["bake", "in.mp4", "--out", "a.usdc", "--out", "./a.usdc"], 1, "given twice"),
    (["track", "in.mp4", "-o", "/dev/null"], 1, "not a regular file"),
    (["track", "in.mp4", "-o", "/dev/full"], 1, "not a regular file"),
    (["track", "in.mp4", "-o", "link.json"], 1, "not a regular file"),
    (["track", "in.mp4", "--fap", "pipe"], 1, "not a regular file"),
    (["track", "in.mp4", "--mapping", "table.json", "-o", "table.json"], 1, "is an input of this run"),
    (["bake", "in.mp4", "--mapping", "table.json", "--out", "table.json"], 1, "is an input of this run"),
    # numbers that are no numbers
    (["track", "imgs", "--fps", "nan"], 2, "a frame rate must be above 0"),
    (["track", "imgs", "--fps", "inf"], 2, "a frame rate must be above 0"),
    (["track", "imgs", "--fps", "-1"], 2, "a frame rate must be above 0"),
    (["track", "imgs", "--fps", "0"], 2, "a frame rate must be above 0"),
    (["bake", "imgs", "--fps", "nan"], 2, "a frame rate must be above 0"),
    (["track", "in.mp4", "--gain", "jawOpen=nan"], 1, "must be a finite number"),
    (["track", "in.mp4", "--gain", "jawOpen=inf"], 1, "must be a finite number"),
    (["track", "in.mp4", "--gain", "jawOpen=x"], 1, "expected CHANNEL=NUMBER"),
    (["track", "in.mp4", "--time-constant", "nan"], 2, "--time-constant"),
    (["track", "in.mp4", "--time-constant", "-1"], 2, "--time-constant"),
    (["track", "in.mp4", "--damping", "nan"], 2, "--damping"),
    (["track", "in.mp4", "--feedback-threshold", "nan"], 2, "--feedback-threshold"),
    (["track", "in.mp4", "--face", "inf,0,10,10"], 2, "expected X,Y,W,H"),
    (["track", "in.mp4", "--face", "nan,nan,nan,nan"], 2, "expected X,Y,W,H"),
    (["track", "in.mp4", "--face", "0,0,-5,10"], 2, "the box is empty"),
    (["track", "in.mp4", "--calibration", "9:3"], 2, "must run forward"),
    (["track", "in.mp4", "--mapping", "nan_gain.json"], 1, "must be finite numbers"),
    (["calibrate", "t.json", "--time-constant", "nan"], 2, "--time-constant"),
    (["bake", "in.mp4", "--preview", "pv.txt"], 1, "a picture needs one of the suffixes"),
    (["bake", "in.mp4", "--preview", "pv"], 1, "a picture needs one of the suffixes"),
    (["receive", "--usd", "t.abc"], 2, "the suffix must be .usd"),
    (["receive", "--out", "t.json"], 2, "the suffix must be .fap"),
    # rigs that are not
    (["bake", "in.mp4", "--rig", "bad.usda", "--out", "o.usdc"], 1, "not a readable USD file (<"),
    (["bake", "in.mp4", "--rig", "in.mp4", "--out", "o.usdc"], 1, "not a readable USD file"),
    (["bake", "in.mp4", "--rig", "pipe", "--out", "o.usdc"], 1, "not a regular file"),
    (["bake", "in.mp4", "--rig", "head_past.usda", "--out", "o.usdc"], 1, "past the mesh's"),
    (["bake", "in.mp4", "--rig", "head_past.usda", "--out", "head_past.usda"], 1, "is an input of this run"),
    # inputs that would hang or read without end
    (["track", "pipe"], 1, "not a regular file or folder"),
    (["track", "in.mp4", "--mapping", "pipe"], 1, "not a regular file"),
    (["track", "in.mp4", "--mapping", "/dev/zero"], 1, "not a regular file"),
    (["calibrate", "pipe"], 1, "not a regular file"),
    (["calibrate", "/dev/zero"], 1, "not a regular file"),
    (["calibrate", "imgs"], 1, "not a regular file"),
    # track files that are not
    (["calibrate", "deep.json"], 1, "nested too deep"),
    (["calibrate", "ints.json"], 1, "a frame must be an object"),
    (["calibrate", "nopoints.json"], 1, "needs 'points'"),
    (["calibrate", "noframe.json"], 1, "'frame' must be a whole number"),
    (["calibrate", "strframe.json"], 1, "'frame' must be a whole number"),
    (["calibrate", "strpoints.json"], 1, "must be two finite numbers"),
    (["calibrate", "3dpoints.json"], 1, "must be two finite numbers"),
    (["calibrate", "nanpoints.json"], 1, "must be two finite numbers"),
    (["calibrate", "hugepoints.json"], 1, "must be two finite numbers"),
    (["calibrate", "nanfps.json"], 1, "a frame rate must be a number above 0"),
    (["calibrate", "negfps.json"], 1, "a frame rate must be a number above 0"),
    (["calibrate", "notrack.json"], 1, "not a liptrack.track/1 document"),
    (["calibrate", "missing.json"], 1, "no such file"),
    (["calibrate", "in.mp4"], 1, "not a readable"),
    (["track", "missing.mp4"], 1, "no such file"),
    # the live link's addresses and numbers
    (["receive", "--port", "99999"], 2, "the port must be 0..65535"),
    (["receive", "--port", "-1"], 2, "the port must be 0..65535"),
    (["receive", "--seconds", "nan"], 2, "--seconds nan"),
    (["receive", "--idle", "-3"], 2, "--idle -3"),
    (["live", "--video", "in.mp4", "--to", "127.0.0.1:99999"], 2, "the port must be 1..65535"),
    (["live", "--video", "in.mp4", "--to", "127.0.0.1:0"], 2, "the port must be 1..65535"),
    (["live", "--video", "in.mp4", "--to", "nowhere.invalid:9817"], 1, "cannot be resolved"),
    (["live", "--video", "in.mp4", "--frames", "0"], 2, "--frames 0"),
    (["live", "--video", "pipe"], 1, "not a regular file or folder"),
]


@pytest.mark.parametrize("args, status, message", CASES, ids=[" ".join(c[0]) for c in CASES])
def test_hostile_input_fails_in_one_line_and_touches_nothing(workdir, capsys, args, status, message):
    before = _snapshot(workdir)
    assert main(args) == status
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("liptrack: ") and message in lines[0], lines
    assert "Traceback" not in err
    assert _snapshot(workdir) == before  # nothing created, nothing changed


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

    before = _snapshot(workdir)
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
    assert _snapshot(workdir) == before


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
    before = _snapshot(workdir)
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
    assert _snapshot(workdir) == before  # the track not recalibrated in place, no file beside it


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

"""Hostile input for the command line (issue 20): a work folder of bad files and the cases
that use it, each with the exit status and the words of the one line it must end in. The test
suite runs every case in-process (tests/test_hostile.py); scripts/benchmark_hostile.py runs them,
and cases that need a whole run, as separate processes and tallies tracebacks, hangs, silent
successes and overwritten inputs."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import cv2
from pxr import Usd

from ..model.retarget import load_mapping, write_mapping
from ..model.rig import DEFAULT_RIG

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


def build_workdir(tmp_path: Path, clip: Path) -> Path:
    """A folder with a clip (a copy of ``clip``), a picture, a folder of pictures, a FIFO, a
    symlink, damaged rigs and tables and a few track files, good and bad: what CASES name."""
    shutil.copy(clip, tmp_path / "in.mp4")
    capture = cv2.VideoCapture(str(clip))
    _, image = capture.read()
    cv2.imwrite(str(tmp_path / "face.png"), image)
    png = (tmp_path / "face.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(png[: len(png) // 2])  # libpng's "Read Error"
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
    return tmp_path


def _damaged_rigs(folder):
    """The default head without liptrack's customData, and with a feature point past its mesh."""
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


def snapshot(folder) -> dict:
    """Every file under ``folder``: size, modification time and mode (lstat: a link as itself)."""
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
    (
        ["track", "cut.png"],
        1,
        "not a readable image (corrupt or unsupported format: libpng error: Read Error)",
    ),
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

"""The command line: outputs on real footage, and one clear line for every bad input."""

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import drawn_mouth, face_box_for

from liptrack.app.cli import main
from liptrack.io.fapfile import read_fap
from liptrack.names import POINT_NAMES, TRACKED


def run_cli(*args, cwd=None):
    proc = subprocess.run(
        [sys.executable, "-m", "liptrack", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )
    return proc.returncode, proc.stdout, proc.stderr


def write_video(path, frames, fps=25.0, colour=True):
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h), colour)
    for f in frames:
        writer.write(f)
    writer.release()


@pytest.fixture(scope="module")
def carphone_track(carphone, tmp_path_factory):
    out = tmp_path_factory.mktemp("carphone")
    code, _, err = run_cli(
        "track",
        carphone,
        "-o",
        out / "t.json",
        "--overlay",
        out / "o.mp4",
        "--debug",
        out / "debug",
        "--fap",
        out / "t.fap",
    )
    assert code == 0, err
    return out, json.loads((out / "t.json").read_text())


def test_no_smoothing_writes_the_points_as_found(carphone_track, carphone, tmp_path):
    """--no-smoothing: the same frames, each one's points as the chain and the loop found them;
    the default smooths them over time: under a pixel in most frames, and the points' path
    from frame to frame shorter (the jitter and the misread frames gone)."""
    _, smooth = carphone_track
    assert main(["track", str(carphone), "-o", str(tmp_path / "raw.json"), "--no-smoothing", "-q"]) == 0
    raw = json.loads((tmp_path / "raw.json").read_text())
    assert [f["status"] for f in raw["frames"]] == [f["status"] for f in smooth["frames"]]
    moves = [
        math.dist(a["points"][n], b["points"][n])
        for a, b in zip(raw["frames"], smooth["frames"], strict=True)
        if a.get("points")
        for n in POINT_NAMES
    ]
    assert 0.0 < np.median(moves) < 1.0, np.median(moves)

    def path(doc):
        p = np.array([[f["points"][n] for n in POINT_NAMES] for f in doc["frames"] if f.get("points")])
        return np.linalg.norm(np.diff(p, axis=0), axis=2).sum()

    assert path(smooth) < 0.8 * path(raw), (path(smooth), path(raw))


def _looked_otherwise(carphone, default: dict, folder: Path, flag: str) -> dict:
    """carphone tracked with ``flag`` (one of the looks' switches): the same frames tracked as
    by ``default``; its track document."""
    out = folder / f"{flag.strip('-')}.json"
    assert main(["track", str(carphone), "-o", str(out), flag, "-q"]) == 0
    doc = json.loads(out.read_text())
    assert [f["status"] in TRACKED for f in doc["frames"]] == [
        f["status"] in TRACKED for f in default["frames"]
    ]
    return doc


def test_both_ways_looks_at_every_frame_mirrored_too(carphone_track, carphone, tmp_path):
    """--both-ways: the same frames tracked, each mouth the average of two looks (the frame as
    it is and mirrored), so the points move a little from the one look's, never far."""
    _, once = carphone_track
    both = _looked_otherwise(carphone, once, tmp_path, "--both-ways")
    moves = [
        math.dist(a["points"][n], b["points"][n])
        for a, b in zip(once["frames"], both["frames"], strict=True)
        if a.get("points") and b.get("points")
        for n in POINT_NAMES
    ]
    width = np.median(
        [math.dist(f["points"]["corner_left"], f["points"]["corner_right"]) for f in once["frames"]]
    )
    assert 0.0 < np.median(moves) < 0.1 * width, (np.median(moves), width)


def test_one_way_looks_at_each_frame_only_as_it_is(carphone_track, carphone, tmp_path):
    """--one-way: the same frames tracked, but a first sight and a mouth the face doubts are
    not looked at mirrored too: those frames' points differ from the default's (carphone's
    small face is doubted on most frames)."""
    _, default = carphone_track
    one = _looked_otherwise(carphone, default, tmp_path, "--one-way")
    moved = [
        max(math.dist(a["points"][n], b["points"][n]) for n in POINT_NAMES)
        for a, b in zip(one["frames"], default["frames"], strict=True)
        if a.get("points") and b.get("points")
    ]
    assert sum(m > 0.5 for m in moved) >= 10, moved


def test_carphone_end_to_end(carphone_track, carphone):
    out, doc = carphone_track
    assert doc["format"] == "liptrack.track/1" and doc["source"] == carphone.name
    assert (doc["width"], doc["height"]) == (176, 144) and abs(doc["fps"] - 29.97) < 0.01
    frames = doc["frames"]
    assert len(frames) == 120
    assert [f["frame"] for f in frames] == list(range(120))
    assert all(b["time"] > a["time"] for a, b in zip(frames, frames[1:], strict=False))
    tracked = [f for f in frames if f["status"] in TRACKED]
    assert len(tracked) >= 110  # the face is in view all along
    for f in frames:
        if f["status"] not in TRACKED:
            assert f["reason"] and "points" not in f
            continue
        assert list(f["points"]) == list(POINT_NAMES)
        values = [v for p in f["points"].values() for v in p] + [
            v for p in f["outer"] + f["inner"] for v in p
        ]
        assert all(math.isfinite(v) for v in values)
        # Inside the face found by the detector.
        fx, fy, fw, fh = f["face"]
        for x, y in f["points"].values():
            assert fx <= x <= fx + fw and fy <= y <= fy + 1.15 * fh, (f["frame"], x, y, f["face"])
        cl, cr = f["points"]["corner_left"], f["points"]["corner_right"]
        assert cl[0] < cr[0]
        assert f["points"]["outer_upper"][1] <= f["points"]["outer_lower"][1]


def test_carphone_feedback(carphone_track, carphone, tmp_path):
    out, doc = carphone_track
    loop = doc["feedback"]
    assert loop["enabled"] and loop["camera"]["alignment_rms_px"] < 1.5 and loop["calibration_frames"][0] == 0
    for f in doc["frames"]:
        if f["status"] == "lost":
            continue
        assert [c["point"] for c in f["feedback"]] == list(POINT_NAMES)
        changed = [c for c in f["feedback"] if c["action"] != "kept"]
        assert (f["status"] == "corrected") == bool(changed)
        for c in changed:
            # A correction is a small move: never farther than the mouth is wide.
            width = np.hypot(*np.subtract(f["points"]["corner_right"], f["points"]["corner_left"]))
            assert np.hypot(*np.subtract(c["tracked"], f["points"][c["point"]])) < width
    code, _, err = run_cli("track", carphone, "-o", tmp_path / "off.json", "--no-feedback", "-q")
    assert code == 0, err
    off = json.loads((tmp_path / "off.json").read_text())
    assert off["feedback"] == {"enabled": False}
    assert all(f["status"] != "corrected" and "feedback" not in f for f in off["frames"])


def test_carphone_faps(carphone_track):
    out, doc = carphone_track
    cal = doc["calibration"]
    assert cal["closed_mouth"] and cal["frames"][0] == 0 and cal["MW0"] > 10
    faps = np.array([[f["faps"][str(k)] for k in (3, 5, 52)] for f in doc["frames"]])
    # A neutral start near zero, then the mouth opens: open_jaw up, FAPs 5 and 52 down.
    first, last = cal["frames"]
    # Within 150 FAPU: about one pixel on this 18-pixel mouth.
    assert np.abs(faps[first : last + 1]).max() < 150
    assert faps[:, 0].max() > 400 and faps[:, 1].min() < -200 and faps[:, 2].min() < -400
    # Weights for the default rig in every frame; the jaw key opens with the mouth.
    assert doc["mapping"] == "default"
    jaw = np.array([f["weights"]["fap03_open_jaw"] for f in doc["frames"]])
    assert jaw[first : last + 1].max() < 0.1 and jaw.max() > 0.4
    stream = read_fap(out / "t.fap")
    assert stream.frame_count == 120 and stream.faps == doc["faps_supported"]
    np.testing.assert_array_equal(stream.values[:, 51], [f["faps"]["52"] for f in doc["frames"]])


def test_calibrate_command_recomputes_from_a_range(carphone_track, tmp_path):
    out, doc = carphone_track
    code, _, err = run_cli(
        "calibrate",
        out / "t.json",
        "--calibration",
        "20:24",
        "-o",
        tmp_path / "c.json",
        "--fap",
        tmp_path / "c.fap",
        "--mirrored",
        "--mapping",
        "arkit",
        "--gain",
        "jawOpen=1.5",
    )
    assert code == 0, err
    again = json.loads((tmp_path / "c.json").read_text())
    assert again["calibration"]["frames"] == [20, 24] and again["mirrored"] is True
    assert again["mapping"] == "ARKit" and "jawOpen" in again["frames"][30]["weights"]
    assert again["frames"][0]["points"] == doc["frames"][0]["points"]  # the track itself is untouched
    # Mirroring swaps which corner is the face's left.
    assert (tmp_path / "c.fap").exists()
    code, _, err = run_cli("calibrate", out / "t.json", "--calibration", "500:600", "-o", tmp_path / "d.json")
    assert code == 1 and "no tracked frame between 500 and 600" in err and "Traceback" not in err
    assert not (tmp_path / "d.json").exists()


def test_carphone_pictures(carphone_track):
    out, _ = carphone_track
    cap = cv2.VideoCapture(str(out / "o.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 120
    ok, frame = cap.read()
    assert ok and frame.shape == (144, 176, 3)
    names = {p.name for p in (out / "debug").iterdir()}
    for stage in ("hue_U", "classes", "M_filter", "lip_box", "snakes"):
        assert f"frame00000_{stage}.png" in names
    sheet = cv2.imread(str(out / "debug" / "stages.png"))
    assert sheet is not None and sheet.shape[0] > 300


def test_image_and_folder_input(tmp_path):
    img, truth = drawn_mouth()
    folder = tmp_path / "stills"
    folder.mkdir()
    for i in range(3):
        cv2.imwrite(str(folder / f"{i:02d}.png"), drawn_mouth(seed=i)[0])
    assert (
        main(
            [
                "track",
                str(folder / "00.png"),
                "-o",
                str(tmp_path / "one.json"),
                "--face",
                "100,60,160,180",
                "--overlay",
                str(tmp_path / "one.png"),
                "-q",
            ]
        )
        == 0
    )
    one = json.loads((tmp_path / "one.json").read_text())
    assert len(one["frames"]) == 1 and one["frames"][0]["status"] == "tracked"
    assert cv2.imread(str(tmp_path / "one.png")).shape == img.shape
    assert (
        main(
            [
                "track",
                str(folder),
                "-o",
                str(tmp_path / "many.json"),
                "--face",
                "100,60,160,180",
                "--stills",
                "-q",
            ]
        )
        == 0
    )
    many = json.loads((tmp_path / "many.json").read_text())
    assert [f["source"] for f in many["frames"]] == ["00.png", "01.png", "02.png"]
    assert all(f["status"] == "tracked" for f in many["frames"])


def test_an_unreadable_picture_in_a_folder_is_a_lost_frame(tmp_path):
    """One damaged file among a folder's pictures costs that frame, not the run; and a picture
    of another size still gets its frame in the overlay video (fitted into the first's size)."""
    folder = tmp_path / "shots"
    folder.mkdir()
    cv2.imwrite(str(folder / "00.png"), drawn_mouth()[0])
    (folder / "01.png").write_bytes(b"not a picture")
    cv2.imwrite(str(folder / "02.png"), cv2.resize(drawn_mouth(seed=2)[0], (270, 216)))
    # (A drawn mouth: the face is given, as no detector finds one on plain skin.)
    code, _, stderr = run_cli(
        "track",
        folder,
        "-o",
        tmp_path / "t.json",
        "--overlay",
        tmp_path / "o.mp4",
        "--face",
        "100,60,160,180",
        "-q",
        cwd=tmp_path,
    )
    assert code == 0, stderr
    assert "1 unreadable picture kept as lost frames: 01.png" in stderr
    frames = json.loads((tmp_path / "t.json").read_text())["frames"]
    assert [f["source"] for f in frames] == ["00.png", "01.png", "02.png"]
    assert frames[1]["status"] == "lost" and frames[1]["reason"].startswith("not a readable image")
    assert frames[0]["status"] == "tracked"
    capture = cv2.VideoCapture(str(tmp_path / "o.mp4"))
    count = 0
    while capture.read()[0]:
        count += 1
    assert count == 3


def _bad_inputs(tmp: Path):
    corrupt = tmp / "corrupt.mp4"
    corrupt.write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(range(256)) * 20)
    empty = tmp / "empty.mp4"
    empty.write_bytes(b"")
    grey = tmp / "grey.mp4"
    g = np.tile(np.linspace(40, 220, 160).astype(np.uint8), (120, 1))  # grey content, not flat
    write_video(grey, [cv2.cvtColor(g, cv2.COLOR_GRAY2BGR)] * 5)
    # A video cut short: FFmpeg decodes its first frame as one flat colour (and logs the damage).
    whole = tmp / "whole.mpg"
    rng = np.random.default_rng(0)
    writer = cv2.VideoWriter(str(whole), cv2.VideoWriter_fourcc(*"PIM1"), 25, (160, 128))
    for _ in range(5):
        writer.write((rng.random((128, 160, 3)) * 255).astype(np.uint8))
    writer.release()
    truncated = tmp / "truncated.mpg"
    truncated.write_bytes(whole.read_bytes()[:1000])
    whole.unlink()
    tiny = tmp / "tiny.png"
    cv2.imwrite(str(tiny), np.full((40, 50, 3), (90, 120, 200), np.uint8))
    good = tmp / "good.png"
    cv2.imwrite(str(good), drawn_mouth()[0])
    empty_dir = tmp / "nothing"
    empty_dir.mkdir()
    return {
        "missing": ([tmp / "nope.mp4"], "no such file"),
        "corrupt": ([corrupt], "not a readable video"),
        "no frames": ([empty], "video"),
        "greyscale": ([grey], "greyscale"),
        "truncated": ([truncated], "blank (one flat colour); is the file damaged or cut short?"),
        "tiny": ([tiny], "smaller than 64"),
        "empty folder": ([empty_dir], "no image files"),
        "face outside": ([good, "--face", "400,300,100,100"], "lies outside"),
        "face not a number": ([good, "--face", "inf,0,10,10"], "X,Y,W,H"),
        "face empty": ([good, "--face", "10,10,0,100"], "the box is empty"),
        "face malformed": ([good, "--face", "1,2,3"], "X,Y,W,H"),
        "unwritable": ([good, "-o", tmp / "no_such_dir" / "t.json"], "does not exist"),
        "output is a folder": ([good, "-o", empty_dir], "is a folder"),
        "bad overlay type": ([good, "--overlay", tmp / "o.xyz"], "unknown overlay type"),
        "bad feedback threshold": ([good, "--feedback-threshold", "0"], "--feedback-threshold"),
        "both ways and one way": ([good, "--both-ways", "--one-way"], "--both-ways and --one-way"),
    }


@pytest.mark.parametrize(
    "case",
    [
        "missing",
        "corrupt",
        "no frames",
        "greyscale",
        "truncated",
        "tiny",
        "empty folder",
        "face outside",
        "face not a number",
        "face empty",
        "face malformed",
        "unwritable",
        "output is a folder",
        "bad overlay type",
        "bad feedback threshold",
        "both ways and one way",
    ],
)
def test_bad_input_is_one_clear_line(case, tmp_path):
    args, message = _bad_inputs(tmp_path)[case]
    before = set(tmp_path.rglob("*"))
    out = ["-o", tmp_path / "out.json"] if "-o" not in map(str, args) else []
    code, stdout, stderr = run_cli("track", *args, *out, "-q", cwd=tmp_path)
    assert code != 0
    assert "Traceback" not in stderr
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("liptrack: ") and message in lines[0], stderr
    # The file is named, and nothing (not even a partial output) was written.
    assert set(tmp_path.rglob("*")) == before


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc (refuses new files)")
def test_an_output_folder_that_refuses_files_is_named(tmp_path):
    """/proc passes the permission check for root but creates no file: the one line names the
    output asked for, not the temporary file beside it."""
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), drawn_mouth()[0])
    code, _, stderr = run_cli("track", good, "-o", "/proc/t.json", "-q", cwd=tmp_path)
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert code != 0 and len(lines) == 1, stderr
    assert lines[0].startswith("liptrack: /proc/t.json: "), stderr


def test_no_face_found_is_lost_unless_a_face_box_is_given(tmp_path):
    """A mouth on plain skin: the face detector finds no face, so no mouth is looked for (never
    a mouth tracked on something that is not a face); given the face as --face, the landmarks
    where they usually lie in such a box place the search, and the mouth is found."""
    img, truth = drawn_mouth()
    path = tmp_path / "mouth.png"
    cv2.imwrite(str(path), img)
    assert main(["track", str(path), "-o", str(tmp_path / "t.json"), "-q"]) == 0
    frame = json.loads((tmp_path / "t.json").read_text())["frames"][0]
    assert frame["status"] == "lost" and frame["reason"] == "no face found"
    box = ",".join(str(v) for v in face_box_for(truth))
    code, _, stderr = run_cli("track", path, "-o", tmp_path / "t.json", f"--face={box}", "-q", cwd=tmp_path)
    assert code == 0, stderr
    # The box reaches above the picture: clipped, with a warning that says so.
    assert "reaches outside the 360x288 frames" in stderr and "clipped to" in stderr
    frame = json.loads((tmp_path / "t.json").read_text())["frames"][0]
    assert frame["status"] == "tracked", frame.get("reason")
    # (The clipped box's usual landmarks lie lower than the unclipped one's: the mouth is still
    # found on the drawn lips, its corners within a few pixels of where the drawn ones are
    # reported: CornerParams.reported_inward and reported_down.)
    from liptrack.analysis.corners import CornerParams, reported_corners

    x, y = frame["points"]["corner_left"]
    tx, ty = reported_corners(truth, CornerParams())["corner_left"]
    assert abs(x - tx) < 6 and abs(y - ty) < 4


def test_cancel_keeps_the_frames_done(carphone, tmp_path):
    from liptrack.app.session import TrackOutputs, track_footage
    from liptrack.io.footage import open_footage

    done = []
    run = track_footage(
        open_footage(carphone),
        outputs=TrackOutputs(json=tmp_path / "t.json", overlay=tmp_path / "o.mp4"),
        on_frame=done.append,
        cancel=lambda: len(done) >= 10,
    )
    doc = json.loads((tmp_path / "t.json").read_text())
    assert run.cancelled and doc["cancelled"] is True
    # Every frame tracked before the cancel is kept: the 10 done and the 2 the smoother held.
    assert [f["frame"] for f in doc["frames"]] == list(range(12))
    cap = cv2.VideoCapture(str(tmp_path / "o.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 12
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.mp4", "t.json"]  # no temporary left

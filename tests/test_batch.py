"""Batches of takes (liptrack/app/batch.py): many inputs, a process pool or a Dask cluster, staged
outputs, skipping what is up to date, failures that stop nothing, Ctrl-C that keeps only
whole takes. Real footage: the carphone clip, cut into takes; the dev clips where present."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import pytest

from liptrack.app.batch import STAGING, SUMMARY, BatchError, find_takes
from liptrack.app.cli import main
from liptrack.io.fapfile import read_fap


def _frames(clip: Path, folder: Path, first: int, count: int) -> Path:
    """Frames first..first+count-1 of ``clip`` as a folder of PNGs (an image-sequence take)."""
    folder.mkdir(parents=True)
    video = cv2.VideoCapture(str(clip))
    video.set(cv2.CAP_PROP_POS_FRAMES, first)
    for k in range(count):
        ok, image = video.read()
        assert ok
        cv2.imwrite(str(folder / f"f{k:04d}.png"), image)
    video.release()
    return folder


@pytest.fixture(scope="module")
def takes(carphone, tmp_path_factory) -> Path:
    """A folder of takes: the carphone video and two image folders cut from it."""
    root = tmp_path_factory.mktemp("takes")
    shutil.copy(carphone, root / "carphone.mp4")
    _frames(carphone, root / "first_half", 0, 60)
    _frames(carphone, root / "second_half", 60, 60)
    (root / "notes.txt").write_text("not a take\n")
    return root


def _summary(out: Path) -> list[dict]:
    document = json.loads((out / f"{SUMMARY}.json").read_text())
    assert document["format"] == "liptrack.batch/1"
    with open(out / f"{SUMMARY}.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["take"] for r in rows] == [t["take"] for t in document["takes"]]
    return document["takes"]


def test_find_takes_reads_folders_of_takes_and_list_files(takes, tmp_path):
    found = find_takes([takes])
    assert [t.name for t in found] == ["carphone", "first_half", "second_half"]
    listing = tmp_path / "takes.txt"
    listing.write_text(f"# two takes\n{takes / 'second_half'}\n\n{takes / 'carphone.mp4'}\n")
    assert [t.name for t in find_takes([listing])] == ["second_half", "carphone"]
    # A folder of images alone is one take; a take named twice is one take.
    assert [t.name for t in find_takes([takes / "first_half", takes / "first_half"])] == ["first_half"]


@pytest.mark.parametrize(
    "inputs, message",
    [
        (["missing.mp4"], "missing.mp4: no such file or folder"),
        (["list.txt"], "list.txt, line 1: nowhere.mp4: no such file or folder"),
        (["empty"], "no takes in this folder"),
        (["a/clip.mp4", "b/clip.mp4"], "two takes would write the same outputs, clip.*"),
    ],
)
def test_bad_take_lists_are_refused_naming_the_problem(tmp_path, inputs, message):
    (tmp_path / "list.txt").write_text("nowhere.mp4\n")
    (tmp_path / "empty").mkdir()
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "clip.mp4").write_bytes(b"x")
    with pytest.raises(BatchError, match=message.replace(".", r"\.").replace("*", r"\*")):
        find_takes([tmp_path / i for i in inputs])


def test_a_batch_on_two_processes_equals_one_take_at_a_time(takes, tmp_path, capsys):
    """Every take's outputs as the single-take command writes them, the summary as table,
    JSON and CSV; a second run skips the takes as up to date, --force redoes them."""
    out = tmp_path / "out"
    argv = ["bake", str(takes), "--out-dir", str(out), "--out", ".fap", "--out", ".json", "--jobs", "2", "-q"]
    assert main(argv) == 0
    table = capsys.readouterr().out
    assert "take" in table and "3 done of 3 takes" in table
    rows = _summary(out)
    assert [(r["take"], r["status"]) for r in rows] == [
        ("carphone", "done"),
        ("first_half", "done"),
        ("second_half", "done"),
    ]
    assert rows[0]["frames"] == 120 and rows[1]["frames"] == rows[2]["frames"] == 60
    assert all(r["seconds"] > 0 for r in rows)
    assert not (out / STAGING).exists()
    # One take through the ordinary command: the same bytes.
    single = tmp_path / "single"
    single.mkdir()
    assert main(["bake", str(takes / "carphone.mp4"), "--out", str(single / "carphone.fap"), "-q"]) == 0
    assert (single / "carphone.fap").read_bytes() == (out / "carphone.fap").read_bytes()
    assert read_fap(out / "first_half.fap").frame_count == 60
    track = json.loads((out / "second_half.json").read_text())
    assert len(track["frames"]) == 60
    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    capsys.readouterr()
    assert main(argv) == 0
    assert "3 up to date of 3 takes" in capsys.readouterr().out
    assert all(p.stat().st_mtime_ns == stamps[p.name] for p in out.glob("*.fap"))
    os.utime(takes / "second_half" / "f0000.png")  # the footage changed: that take is redone
    assert main(argv) == 0
    assert [r["status"] for r in _summary(out)] == ["up to date", "up to date", "done"]
    assert main([*argv, "--force"]) == 0
    assert [r["status"] for r in _summary(out)] == ["done"] * 3


def test_a_failing_take_does_not_stop_the_others(takes, tmp_path, capsys):
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"this is no video" * 100)
    out = tmp_path / "out"
    argv = ["track", str(bad), str(takes / "first_half"), "--out-dir", str(out), "--jobs", "2", "-q"]
    assert main(argv) == 1
    rows = {r["take"]: r for r in _summary(out)}
    assert rows["broken"]["status"] == "failed" and "broken.mp4" in rows["broken"]["message"]
    assert rows["first_half"]["status"] == "done"
    assert (out / "first_half.track.json").is_file() and not (out / "broken.track.json").exists()
    assert "1 done, 1 failed of 2 takes" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["bake", "A", "B"], "2 inputs: give --out-dir DIR"),
        (["bake", "A", "--jobs", "2"], "--jobs is for batches"),
        (["bake", "A", "--out-dir", "O", "--jobs", "0"], "--jobs must be at least 1"),
        (["bake", "A", "--out-dir", "O", "--out", "x.usdc"], "give each take's suffix"),
        (["bake", "A", "--out-dir", "O", "--out", ".abc"], "unknown output type"),
        (["bake", "A", "--out-dir", "O", "--face", "1,2,3,4"], "--face names one take's file"),
        (["track", "A", "--out-dir", "O", "-o", "t.json"], "-o names one take's file"),
    ],
)
def test_batch_usage_errors_are_one_line_and_write_nothing(tmp_path, capsys, argv, message):
    os.chdir(tmp_path)
    Path("A").write_bytes(b"x")
    Path("B").write_bytes(b"x")
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["A", "B"]


def test_an_output_onto_an_input_is_refused_before_any_work(takes, tmp_path, capsys):
    """Takes a.mp4 and a.overlay.mp4 in their own folder: a's overlay would replace the
    second take's footage. Refused before any work, nothing made."""
    folder = tmp_path / "in"
    folder.mkdir()
    for name in ("a.mp4", "a.overlay.mp4"):
        shutil.copy(takes / "carphone.mp4", folder / name)
    before = sorted(p.name for p in folder.iterdir())
    assert main(["bake", str(folder), "--out-dir", str(folder), "--overlay", ".mp4", "-q"]) == 1
    assert "a.overlay.mp4: is an input of this run" in capsys.readouterr().err
    assert sorted(p.name for p in folder.iterdir()) == before


def test_ctrl_c_keeps_the_finished_takes_whole_and_leaves_nothing_of_the_others(takes, tmp_path):
    out = tmp_path / "out"
    listing = tmp_path / "takes.txt"
    # Eight takes: the first half, then copies of the carphone video under other names.
    many = [takes / "first_half"]
    for k in range(7):
        shutil.copy(takes / "carphone.mp4", tmp_path / f"copy{k}.mp4")
        many.append(tmp_path / f"copy{k}.mp4")
    listing.write_text("\n".join(str(p) for p in many) + "\n")
    command = [sys.executable, "-m", "liptrack", "bake", str(listing), "--out-dir", str(out)]
    command += ["--out", ".fap", "--jobs", "2", "-q"]
    # The batch as a terminal runs it, Ctrl-C at its default: a test run in the background of a
    # shell without job control (make test &) would hand it SIGINT ignored.
    process = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120
    while not list(out.glob("*.fap")) and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr[-2000:]
    assert "cancelled" in stderr
    rows = _summary(out)
    done = [r["take"] for r in rows if r["status"] == "done"]
    assert done and any(r["status"] == "cancelled" for r in rows)
    faps = sorted(p.stem for p in out.glob("*.fap"))
    assert faps == sorted(done)  # every output there is a finished take's, and whole
    for name in faps:
        assert read_fap(out / f"{name}.fap").frame_count in (60, 120)
    assert not (out / STAGING).exists()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def _bake_on_cluster(inputs, out: Path, extra=()) -> int:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        return main(
            ["bake", *map(str, inputs), "--out-dir", str(out), "--cluster", cluster.scheduler_address, "-q"]
            + list(extra)
        )


def test_a_batch_on_a_local_dask_cluster_equals_the_local_run(takes, tmp_path):
    extra = ["--out", ".fap", "--out", ".usda"]
    assert main(["bake", str(takes), "--out-dir", str(tmp_path / "local"), "--jobs", "2", "-q", *extra]) == 0
    assert _bake_on_cluster([takes], tmp_path / "cluster", extra) == 0
    for name in ("carphone", "first_half", "second_half"):
        local = (tmp_path / "local" / f"{name}.fap").read_bytes()
        assert (tmp_path / "cluster" / f"{name}.fap").read_bytes() == local
        assert (tmp_path / "cluster" / f"{name}.usda").is_file()
        assert (tmp_path / "cluster" / f"{name}.rig.usdc").is_file()
    assert [r["status"] for r in _summary(tmp_path / "cluster")] == ["done"] * 3


def test_dev_clips_bake_on_a_local_cluster_as_here(dev_data, tmp_path):
    clips = [
        dev_data / "grid_bbaf2n.mpg",
        dev_data / "clips" / "pcavs_00473.mp4",
        dev_data / "tpsmm_driving.mp4",
    ]
    assert main(["bake", *map(str, clips), "--out-dir", str(tmp_path / "local"), "--out", ".fap", "-q"]) == 0
    assert _bake_on_cluster(clips, tmp_path / "cluster", ["--out", ".fap"]) == 0
    for clip in clips:
        name = f"{clip.stem}.fap"
        assert (tmp_path / "cluster" / name).read_bytes() == (tmp_path / "local" / name).read_bytes()


def test_no_scheduler_at_the_cluster_address_is_one_line(takes, tmp_path, capsys):
    pytest.importorskip("distributed")
    out = tmp_path / "out"
    assert (
        main(
            [
                "track",
                str(takes / "first_half"),
                "--out-dir",
                str(out),
                "--cluster",
                "tcp://127.0.0.1:9",
                "-q",
            ]
        )
        == 1
    )
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no Dask scheduler answers there" in err


def test_blas_and_opencv_run_on_one_thread_while_a_job_runs_and_are_given_back(carphone):
    """The chain's and the loop's pieces of work are small: a library's thread pool only
    spins between them (a 2-process batch a fifth slower, an HD track a seventh). While a
    job runs, numpy's BLAS and OpenCV each have one thread; after it, the caller's settings."""
    import cv2
    from threadpoolctl import threadpool_info

    from liptrack.app.session import RunOptions, track_footage
    from liptrack.io.footage import open_footage

    def threads():
        blas = {
            pool["filepath"]: pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"
        }
        return blas, cv2.getNumThreads()

    cv2.setNumThreads(2)
    before = threads()
    assert before[0], "numpy has no BLAS that threadpoolctl sees"
    seen = []
    footage = open_footage(carphone)
    track_footage(footage, RunOptions(), on_frame=lambda result: seen.append(threads()))
    assert seen and all(t == (dict.fromkeys(before[0], 1), 1) for t in seen)
    assert threads() == before


def test_a_take_s_staging_folder_survives_another_take_removing_the_empty_root(tmp_path, monkeypatch):
    """Two takes at once: one that has just finished removes the staging root when it is empty,
    which can fall between the other's creating the root and its own folder (that take failed
    with "No such file or directory" in a clean-clone CI run). The folder is made again."""
    from pathlib import Path

    from liptrack.app import batch

    root = tmp_path / batch.STAGING
    folder = root / "take-0001"
    real_mkdir = Path.mkdir
    raced = []

    def mkdir(self, *args, **kwargs):
        if self == folder and not raced:
            raced.append(True)
            real_mkdir(root)  # this take made the root ...
            root.rmdir()  # ... and the other take's clean-up removed it, still empty
            raise FileNotFoundError(2, "No such file or directory", str(self))
        return real_mkdir(self, *args, **kwargs)

    monkeypatch.setattr(Path, "mkdir", mkdir)
    batch._make_staging(folder)
    assert raced and folder.is_dir()

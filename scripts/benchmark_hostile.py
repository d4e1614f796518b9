"""Hostile input, tallied as a user meets it (issue 20's targets): every case of
liptrack.bench.hostile, and cases that need a whole run, through ``python -m liptrack`` as a
separate process each (tracebacks, hangs and what reaches the terminal are the process's);
then the live link under hostile datagrams, in one process (the receiver's memory and takes)
and the sender under a flood of ROI requests.

    python scripts/benchmark_hostile.py [--out out/bench] [--timeout 120] [--jobs 2]

Writes out/bench/hostile.md (the tally against the targets, each case's line) and
hostile.json. Exit 1 when any target is missed.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import signal
import socket
import stat
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from liptrack.atomic import atomic_path
from liptrack.bench.hostile import CASES, build_workdir, snapshot
from liptrack.io.footage import open_footage, sample_clip


@dataclass
class Case:
    """A command and what it must do: its exit status, words of its last stderr line, the
    files it must leave (made) and must not (absent); every other file stays as it was."""

    args: list[str]
    status: int
    message: str
    made: tuple[str, ...] = ()
    absent: tuple[str, ...] = ()
    one_line: bool = True
    #: Send SIGTERM this many seconds in (a cancelled run: complete outputs or none).
    terminate: float | None = None
    outcome: dict = field(default_factory=dict)


def whole_runs() -> list[Case]:
    """Cases that track first and fail (or must not) afterwards: asked-for outputs that cannot
    be made, faces that are not there, a FIFO among pictures, a cancelled run."""
    return [
        Case(
            ["bake", "in.mp4", "--calibration", "500:600", "-q"],
            1,
            "in.usdc not written",
            absent=("in.usdc",),
            one_line=False,
        ),
        Case(
            ["track", "in.mp4", "--calibration", "500:600", "--fap", "x.fap", "-q"],
            1,
            "x.fap not written",
            made=("in.track.json",),
            absent=("x.fap",),
            one_line=False,
        ),
        Case(
            ["track", "in.mp4", "--face", "0,0,3,3", "--fap", "t.fap", "-q"],
            1,
            "t.fap not written",
            made=("in.track.json",),
            absent=("t.fap",),
            one_line=False,
        ),
        Case(["track", "blank.png", "--fap", "b.fap", "-q"], 1, "the picture is blank", absent=("b.fap",)),
        Case(["bake", "blank.avi", "--out", "b.usdc", "-q"], 1, "the picture is blank", absent=("b.usdc",)),
        Case(
            ["bake", "noface.avi", "--out", "n.usdc", "-q"],
            1,
            "n.usdc not written",
            absent=("n.usdc",),
            one_line=False,
        ),
        Case(["track", "in.mp4", "-o", "/dev/stdout", "-q"], 1, "not a regular file"),
        Case(["track", "in.mp4", "--overlay", "link.json", "-q"], 1, "not a regular file"),
        Case(["bake", "in.mp4", "--out", "/dev/null", "-q"], 1, "not a regular file"),
        Case(
            ["track", "fifo_imgs", "--stills", "-q"],
            0,
            "1 entry left out, not regular files: f001.png",
            made=("fifo_imgs.track.json",),
            one_line=False,
        ),
        Case(
            ["track", "in.mp4", "--overlay", "ov.mp4", "-o", "s.json", "-q"],
            130,
            "cancelled",
            terminate=1.0,
            one_line=False,
        ),
        Case(
            ["bake", "in.mp4", "--out", "c.usdc", "--out", "c.glb", "-q"],
            130,
            "cancelled",
            terminate=1.3,
            one_line=False,
        ),
    ]


def extra_files(folder: Path) -> None:
    """What the whole runs need beside the hostile work folder: a blank picture and clip, a
    clip with no face (a textured wall) and a folder of pictures with a FIFO among them."""
    cv2.imwrite(str(folder / "blank.png"), np.full((240, 320, 3), 128, np.uint8))
    rng = np.random.default_rng(3)
    for name, frame in (
        ("blank.avi", lambda: np.full((144, 176, 3), 90, np.uint8)),
        ("noface.avi", lambda: rng.integers(60, 200, (144, 176, 3), dtype=np.uint8)),
    ):
        writer = cv2.VideoWriter(str(folder / name), cv2.VideoWriter_fourcc(*"MJPG"), 25, (176, 144))
        for _ in range(30):
            writer.write(cv2.GaussianBlur(frame(), (0, 0), 2))
        writer.release()
    (folder / "fifo_imgs").mkdir()
    shutil.copy(folder / "imgs" / "f000.png", folder / "fifo_imgs" / "f000.png")
    os.mkfifo(folder / "fifo_imgs" / "f001.png")


def _copy(source: str, target: str) -> None:
    """copytree's copy, FIFOs made anew (they cannot be copied)."""
    if stat.S_ISFIFO(os.lstat(source).st_mode):
        os.mkfifo(target)
    else:
        shutil.copy2(source, target)


def run_case(case: Case, template: Path, timeout: float) -> Case:
    """Run one case in its own copy of the work folder and judge it."""
    with tempfile.TemporaryDirectory(prefix="hostile-") as tmp:
        folder = Path(tmp) / "w"
        shutil.copytree(template, folder, symlinks=True, copy_function=_copy)
        before = snapshot(folder)
        start = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-m", "liptrack", *case.args],
            cwd=folder,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        hang = False
        try:
            if case.terminate is not None:
                try:
                    proc.wait(timeout=case.terminate)
                except subprocess.TimeoutExpired:
                    proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            hang = True
            proc.kill()
            out, err = proc.communicate()
        seconds = time.perf_counter() - start
        after = snapshot(folder)
        problems = []
        if hang:
            problems.append("hang")
        if "Traceback" in err:
            problems.append("traceback")
        status = proc.returncode
        finished_early = case.terminate is not None and status == 0  # quicker than the signal
        if status != case.status and not finished_early and not hang:
            problems.append("silent success" if status == 0 else f"exit {status}, not {case.status}")
        lines = [line for line in err.splitlines() if line.strip()]
        if case.message and not finished_early and not any(case.message in line for line in lines):
            problems.append("message")
        if case.one_line and (len(lines) != 1 or not lines[0].startswith("liptrack: ")):
            problems.append("not one line")
        changed = [p for p in before if after.get(p) != before[p]]
        if changed:
            problems.append("overwrote an input")
        made = [os.path.relpath(p, folder) for p in after if p not in before]
        expected = set(case.made)
        if case.terminate is None:
            missing = [m for m in case.made if m not in made]
            if missing:
                problems.append("silent success" if status == 0 else "output missing")
            unexpected = [m for m in made if m not in expected]
        else:
            unexpected = [m for m in made if ".part" in m or m.startswith(".")]
            for m in made:  # what a cancelled run leaves is complete
                if m.endswith(".json"):
                    try:
                        json.loads((folder / m).read_text())
                    except ValueError:
                        problems.append("partial output")
        if any(a in made for a in case.absent) or unexpected:
            problems.append("partial output" if unexpected else "asked-for output claimed")
        case.outcome = {
            "status": status,
            "seconds": round(seconds, 2),
            "problems": sorted(set(problems)),
            "stderr": lines[-3:],
            "made": sorted(made),
            "stdout_bytes": len(out),
        }
    return case


# -- the live link ----------------------------------------------------------------------------


def _patched(packet: bytes, index: int, value: int) -> bytes:
    """``packet`` with byte ``index`` set to ``value``."""
    out = bytearray(packet)
    out[index] = value
    return bytes(out)


def _rss_mb() -> float:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def live_link() -> dict:
    """The receiver under hostile datagrams (one process: its memory, its takes) and the
    sender under a flood of ROI requests."""
    from liptrack.app.live import (
        ANSWER,
        HELLO,
        ROI,
        Receiver,
        Sender,
        encode_answer,
        encode_fap,
        encode_hello,
        encode_roi,
        write_takes,
    )

    def udp():
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        return s

    def hello(session):
        return encode_hello(session, 25.0, int(time.time() * 1e6))

    def deliver(receiver, sock, packets):
        crashed = None
        for i, packet in enumerate(packets):
            sock.sendto(packet, ("127.0.0.1", receiver.port))
            if i % 100 == 99:
                try:
                    receiver.poll()
                except Exception as exc:  # what the tally counts: a receiver that dies
                    crashed = f"{type(exc).__name__}: {exc}"
        for _ in range(10):
            try:
                receiver.poll()
            except Exception as exc:
                crashed = f"{type(exc).__name__}: {exc}"
            time.sleep(0.005)
        return crashed

    report: dict = {}
    sock = udp()
    # One malformed datagram after a real take's frames: the take must survive and be written.
    answer = encode_answer(7, 9, [("outer_lower", "replaced", 1.0, 2.0)], {52: -100})
    malformed = {
        "LTH1 alone": b"LTH1",
        "truncated HELLO": hello(7)[:30],
        "LTA1abc": b"LTA1abc",
        "ANSWER point 200": _patched(answer, 13, 200),
        "ANSWER action 9": _patched(answer, 14, 9),
        "HELLO fps 0": encode_hello(8, 0.0, 0),
        "HELLO fps inf": encode_hello(8, float("inf"), 0),
        "HELLO start 0": encode_hello(8, 25.0, 0),
        "empty": b"",
        "ROI garbage": ROI + b"\xff" * 7,
    }
    kept = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, packet in malformed.items():
            receiver = Receiver(check=False)
            frames = [hello(7)] + [encode_fap(7, f, 0.0, {3: 100 + f}) for f in range(10)]
            crashed = deliver(receiver, sock, frames + [packet] + [encode_fap(7, 8, 0.0, {3: 0})])
            if name.startswith("HELLO fps") or name == "HELLO start 0":  # then a frame of that session
                crashed = crashed or deliver(receiver, sock, [encode_fap(8, 1, 0.0, {3: 5})])
            path = Path(tmp) / f"{len(kept)}.fap"
            written = write_takes(receiver, fap=path) if not crashed else []
            kept[name] = {"crashed": crashed, "take_written": bool(written)}
            receiver.socket.close()
    report["one datagram"] = kept
    # Memory: frame numbers jumping by 2047, random frame numbers, 20,000 HELLOs.
    receiver = Receiver(check=False)
    base = _rss_mb()
    rng = np.random.default_rng(5)
    attacks = [hello(9)] + [encode_fap(9, (2047 * i) & 0xFFF, 0.0, {}) for i in range(1000)]
    attacks += [encode_fap(9, int(f), 0.0, {3: 1}) for f in rng.integers(0, 4096, 100_000)]
    attacks += [hello(1000 + i) for i in range(20_000)]
    attacks += [[HELLO, ROI, ANSWER][rng.integers(3)] + rng.bytes(int(rng.integers(60))) for _ in range(5000)]
    crashed = deliver(receiver, sock, attacks)
    with tempfile.TemporaryDirectory() as tmp:
        files = write_takes(receiver, fap=Path(tmp) / "take.fap") if not crashed else []
        report["flood"] = {
            "packets": len(attacks),
            "crashed": crashed,
            "rss_growth_mb": round(_rss_mb() - base, 1),
            "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
            "takes": len(receiver.takes),
            "files_written": len(files),
            "dropped": sum(receiver.dropped.values()),
        }
    receiver.socket.close()
    # The sender under ROI requests: from a third party (never arrive: its socket is
    # connected to its receiver) and 200 a second from its own receiver.
    footage = open_footage(sample_clip())
    images = [f.image for f in footage][:60]

    def stream(flood: bool) -> dict:
        receiver = Receiver(check=False)
        sender = Sender(("127.0.0.1", receiver.port), footage.fps, footage.width, footage.height)
        third = udp()
        start = time.perf_counter()
        for i, image in enumerate(images):
            if flood:
                for _ in range(8):  # 200 a second at 25 fps, from each
                    third.sendto(
                        encode_roi(sender.session, max(0, i - 1), ["outer_lower"]),
                        sender.socket.getsockname(),
                    )
                    receiver.socket.sendto(
                        encode_roi(sender.session, max(0, i - 1), ["outer_lower"]),
                        sender.socket.getsockname(),
                    )
                receiver.socket.sendto(b"LTR1", sender.socket.getsockname())
            try:
                sender.push(image, i)
                sender.poll()
            except Exception as exc:
                return {"crashed": f"{type(exc).__name__}: {exc}"}
            receiver.poll()
        sender.finish()
        seconds = time.perf_counter() - start
        out = {
            "frames_per_second": round(len(images) / seconds, 1),
            "answered": sender.answered,
            "crashed": None,
        }
        sender.socket.close()
        receiver.socket.close()
        third.close()
        return out

    stream(False)  # compiled loops and caches warm
    report["sender"] = {"quiet": stream(False), "flooded": stream(True)}
    sock.close()
    return report


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=Path("out/bench"))
    parser.add_argument(
        "--timeout", type=float, default=120.0, help="seconds a case may take before it is a hang"
    )
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="hostile-template-") as tmp:
        template = build_workdir(Path(tmp), sample_clip())
        extra_files(template)
        cases = [Case(list(a), s, m) for a, s, m in CASES] + whole_runs()
        done = 0
        results = []
        with ThreadPoolExecutor(args.jobs) as pool:
            for case in pool.map(lambda c: run_case(c, template, args.timeout), cases):
                done += 1
                results.append(case)
                mark = "ok" if not case.outcome["problems"] else ", ".join(case.outcome["problems"])
                print(f"[{done}/{len(cases)}] {' '.join(case.args)}: {mark}", file=sys.stderr)
    link = live_link()
    tally = {
        "cases": len(results),
        "traceback": sum("traceback" in c.outcome["problems"] for c in results),
        "exit 0 with bad, partial or missing output": sum(
            bool(
                {"silent success", "partial output", "asked-for output claimed"} & set(c.outcome["problems"])
            )
            for c in results
        ),
        "hangs": sum("hang" in c.outcome["problems"] for c in results),
        "outputs overwriting an input or a device": sum(
            "overwrote an input" in c.outcome["problems"] for c in results
        ),
        "other problems (status, message, more than one line)": sum(
            bool(
                set(c.outcome["problems"])
                - {
                    "traceback",
                    "silent success",
                    "partial output",
                    "asked-for output claimed",
                    "hang",
                    "overwrote an input",
                }
            )
            for c in results
        ),
    }
    one = link["one datagram"]
    flood, sender = link["flood"], link["sender"]
    lost_takes = [k for k, v in one.items() if v["crashed"] or not v["take_written"]]
    stall = sender["flooded"].get("frames_per_second", 0) / max(
        1e-9, sender["quiet"].get("frames_per_second", 1)
    )
    targets = [
        ("cases ending in a traceback", tally["traceback"], "0", tally["traceback"] == 0),
        (
            "cases exiting 0 with bad, partial or missing output",
            tally["exit 0 with bad, partial or missing output"],
            "0",
            tally["exit 0 with bad, partial or missing output"] == 0,
        ),
        ("hangs", tally["hangs"], "0", tally["hangs"] == 0),
        (
            "ways an output overwrites an input or a device",
            tally["outputs overwriting an input or a device"],
            "0",
            tally["outputs overwriting an input or a device"] == 0,
        ),
        (
            "receiver: crash or loss of the take from one datagram",
            f"{len(lost_takes)} of {len(one)} datagrams",
            "never",
            not lost_takes,
        ),
        (
            "receiver memory under hostile packets",
            f"+{flood['rss_growth_mb']} MB over {flood['packets']} packets",
            "<= 64 MB",
            flood["rss_growth_mb"] <= 64 and not flood["crashed"],
        ),
        (
            "sender stalled by ROI requests",
            f"{stall:.2f} of its quiet frame rate",
            "no (>= 0.5)",
            stall >= 0.5 and not sender["flooded"].get("crashed"),
        ),
    ]
    lines = [
        "# Hostile input (scripts/benchmark_hostile.py)",
        "",
        f"{len(results)} command-line cases, each `python -m liptrack ...` in its own process and "
        "its own copy of the work folder (liptrack.bench.hostile), then the live link in one process.",
        "",
        "| measure | now | target | met |",
        "|---|---|---|---|",
        *[
            f"| {name} | {now} | {target} | {'yes' if ok else '**no**'} |"
            for name, now, target, ok in targets
        ],
        "",
        f"Other problems (wrong status, wrong words, more than one line): "
        f"{tally['other problems (status, message, more than one line)']}.",
        "",
        f"Receiver flood: {flood['packets']} packets, {flood['dropped']} dropped, "
        f"{flood['takes']} takes kept, {flood['files_written']} files written, "
        f"peak RSS {flood['peak_rss_mb']} MB. Sender: {sender['quiet'].get('frames_per_second')} "
        f"frames/s quiet, {sender['flooded'].get('frames_per_second')} under 200 ROI requests/s "
        f"from its receiver and as many from a third party "
        f"({sender['flooded'].get('answered')} answered).",
        "",
        "## One datagram after a take's frames",
        "",
        "| datagram | receiver | take written |",
        "|---|---|---|",
        *[
            f"| {k} | {v['crashed'] or 'survived'} | {'yes' if v['take_written'] else '**no**'} |"
            for k, v in one.items()
        ],
        "",
        "## Cases",
        "",
        "| command | exit | seconds | last line | problems |",
        "|---|---|---|---|---|",
    ]
    for case in results:
        o = case.outcome
        last = (o["stderr"][-1] if o["stderr"] else "").replace("|", "\\|")
        lines.append(
            f"| `{' '.join(case.args)}` | {o['status']} | {o['seconds']} | {last[:140]} | "
            f"{', '.join(o['problems']) or '-'} |"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out / "hostile.md") as path:
        Path(path).write_text("\n".join(lines) + "\n")
    document = {
        "tally": tally,
        "targets": [
            dict(zip(("measure", "now", "target", "met"), map(str, t), strict=True)) for t in targets
        ],
        "live": link,
        "cases": [{"args": c.args, **c.outcome} for c in results],
    }
    with atomic_path(args.out / "hostile.json") as path:
        Path(path).write_text(json.dumps(document, indent=1))
    print("\n".join(lines[4 : 4 + 2 + len(targets)]))
    print(f"-> {args.out / 'hostile.md'}")
    return 0 if all(t[3] for t in targets) else 1


if __name__ == "__main__":
    sys.exit(main())

"""The whole job as a user waits for it: commands' wall time, where it goes, batches.

    python scripts/benchmark_job.py [--dev ../shared/data/dev] [--out out/bench] [--repeat 3]
                                    [--no-peer] [--no-batch]

Measured side by side in one run, each command in a fresh process (its wall time, the median
of --repeat runs):

* ``liptrack track`` on a webcam-sized clip (ggress, 640x480, 140 frames), the same looped
  forth and back to 587 frames (the length of the issue's webcam clip), and the longest dev
  clip (yiranran, 1280x720, 607 frames), loop on, against the peer the dev references
  come from: dlib's HOG face detector and 68-point predictor on every frame, as its examples
  run it (upsampled once) and without upsampling; the whole process too (imports, models,
  decoding). Target: 15 times faster. Also with ``--both-ways`` (every frame looked at mirrored
  too: a second chain run a frame). The peer needs ``pip install -e '.[peer]'`` (editable, as
  make installs: a plain install puts a copy of liptrack ahead of the checkout).
* one photo (``liptrack track photo.jpg``; target 0.8 s) and ``liptrack bake`` of the 75 GRID
  frames to USD + GLB + .fap (target 1.5 s).
* where a track's time goes: imports, compiled loops, set-up (rig, model, loop), decoding,
  the chain, the loop, writing; and frame for frame, the built loops against numba's JIT in
  one process (blocks of frames alternating).
* a batch of the 18 dev clips (``bake --out-dir``, .usdc + .fap): --jobs 1, --jobs 2 (target
  1.8 times faster) and a 2-worker local Dask cluster (target within 15 % of --jobs 2), in
  --repeat rounds of the three (medians, and each round's ratios).

Writes out/bench/job.md, job.json and job.png.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WEBCAM = "clips/ggress_1749044539.mp4"
LONG = "clips/yiranran_31.mp4"
PHOTO = "300w_helen_297461011_1.jpg"
GRID = "grid_bbaf2n.mpg"

#: The peer: dlib on every frame, the whole process (imports, models, decoding) timed by the caller.
PEER = """
import sys, cv2, dlib, face_recognition_models as models
detector = dlib.get_frontal_face_detector()
predictor = dlib.shape_predictor(models.pose_predictor_model_location())
upsample = int(sys.argv[2])
video = cv2.VideoCapture(sys.argv[1])
frames = found = 0
while True:
    ok, image = video.read()
    if not ok:
        break
    faces = detector(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), upsample)
    if faces:
        shape = predictor(image, faces[0])
        found += 1
    frames += 1
print("PEER", frames, found)
"""

#: Where one track's time goes, in one process, in the order the command runs it.
BREAKDOWN = """
import sys, time
t0 = time.perf_counter()
from liptrack.model.faps import add_faps
from liptrack.loop.feedback import FeedbackLoop
from liptrack.io.footage import open_footage
from liptrack.analysis.tracker import Tracker, compile_loops
from liptrack.io.trackfile import track_document, write_track
from liptrack.app.session import one_thread_per_library
t1 = time.perf_counter()
compile_loops()
t2 = time.perf_counter()
footage = open_footage(sys.argv[1])
tracker = Tracker(fps=footage.fps)
loop = FeedbackLoop(footage.width, footage.height)
t3 = time.perf_counter()
# The libraries' threads as a track sets them; the context kept referenced (a context
# manager left to the garbage collector is closed at once, and the libraries' idle threads
# then spin on the second core).
limits = one_thread_per_library(opencv=footage.is_video)
limits.__enter__()
decode = chain = check = 0.0
done = []
frames = iter(footage)
while True:
    a = time.perf_counter()
    frame = next(frames, None)
    if frame is None:
        break
    b = time.perf_counter()
    result = tracker.track(frame.image, frame.index, frame.time)
    c = time.perf_counter()
    done += [r for _, r in loop.push(frame.image, result)]
    decode, chain, check = decode + b - a, chain + c - b, check + time.perf_counter() - c
a = time.perf_counter()
done += [r for _, r in loop.finish()]
check += time.perf_counter() - a
a = time.perf_counter()
frames = [r.to_json() for r in done]
document = track_document(str(footage.path), footage.width, footage.height, footage.fps, frames)
add_faps(document)
write_track(sys.argv[2], document)
t4 = time.perf_counter()
from liptrack.analysis import kernels
print("BREAKDOWN", len(done), t1 - t0, t2 - t1, t3 - t2, decode, chain, check, t4 - a, kernels.mode())
"""
PARTS = ("imports", "compiled loops", "set-up", "decoding", "chain", "loop", "writing")

#: Frame for frame, the built loops against numba's JIT in one process: two trackers (and
#: loops) on the same frames, the modules' loops swapped between blocks of 20 frames, the
#: order alternating (the machine's speed drifts by the minute; fresh processes cannot tell).
LOOPS_PER_FRAME = """
import importlib, sys, time
from liptrack.analysis import kernels
from liptrack.analysis.tracker import Tracker, compile_loops
from liptrack.app.session import one_thread_per_library
from liptrack.io.footage import open_footage
from liptrack.loop.feedback import FeedbackLoop
for name in kernels.KERNEL_MODULES:
    importlib.import_module(name)
compile_loops()
if kernels.mode() != "built":
    print("PERFRAME none")
    sys.exit()
built = {f: getattr(sys.modules[f.__module__], f.__name__) for f in kernels._declared}
kernels._use_jit()
jit = {f: getattr(sys.modules[f.__module__], f.__name__) for f in kernels._declared}
footage = open_footage(sys.argv[1])
frames = list(footage)
limits = one_thread_per_library(opencv=True)  # kept referenced, as in BREAKDOWN
limits.__enter__()
runs = {}
for name, table in (("built", built), ("jit", jit)):
    runs[name] = [table, Tracker(fps=footage.fps), FeedbackLoop(footage.width, footage.height), 0.0]
    for f, g in table.items():  # a first frame each: the JIT's loops loaded from its cache
        setattr(sys.modules[f.__module__], f.__name__, g)
    Tracker(fps=footage.fps).track(frames[0].image, 0, 0.0)
for k in range(0, len(frames), 20):
    for name in (("built", "jit") if k // 20 % 2 == 0 else ("jit", "built")):
        run = runs[name]
        for f, g in run[0].items():
            setattr(sys.modules[f.__module__], f.__name__, g)
        start = time.perf_counter()
        for frame in frames[k : k + 20]:
            run[2].push(frame.image, run[1].track(frame.image, frame.index, frame.time))
        run[3] += time.perf_counter() - start
print("PERFRAME", len(frames), runs["built"][3], runs["jit"][3])
"""


def walls(command: list[str], repeat: int = 1, env=None) -> list[float]:
    """The wall times of ``repeat`` runs of ``command`` (seconds); a failure stops the benchmark."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        out = subprocess.run(command, capture_output=True, text=True, env=env)
        times.append(time.perf_counter() - start)
        if out.returncode != 0:
            raise SystemExit(f"{' '.join(command)} failed:\n{out.stderr[-2000:]}")
    return times


def built_and_jit(command: list[str], repeat: int) -> tuple[list[float], list[float]]:
    """``repeat`` runs of ``command`` with the built loops and as many with numba's JIT,
    alternating (the machine's speed drifts by the minute): their wall times."""
    built, jit = [], []
    for _ in range(repeat):
        built += walls(command)
        jit += walls(command, env=JIT)
    return built, jit


def wall(command: list[str], repeat: int = 1, env=None) -> float:
    """The median wall time of ``command`` (seconds)."""
    return statistics.median(walls(command, repeat, env))


#: The environment of a run with numba's JIT loops instead of the built ones (kernels.py).
JIT = {**os.environ, "LIPTRACK_LOOPS": "jit"}


def liptrack(*args) -> list[str]:
    return [sys.executable, "-m", "liptrack", *map(str, args)]


#: The issue's webcam clip is 587 frames of 512x480; the webcam-sized dev clip looped forth
#: and back to that length stands in for it (real footage, continuous motion).
LOOPED_FRAMES = 587


def looped(clip: Path, out: Path, frames: int = LOOPED_FRAMES) -> Path:
    """``clip`` played forth and back until it is ``frames`` long, as an mp4 in ``out``."""
    import cv2

    video = cv2.VideoCapture(str(clip))
    images = []
    while True:
        ok, image = video.read()
        if not ok:
            break
        images.append(image)
    order = list(range(len(images))) + list(range(len(images) - 2, 0, -1))
    path = out / f"{clip.stem}_looped{frames}.mp4"
    h, w = images[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (w, h))
    for k in range(frames):
        writer.write(images[order[k % len(order)]])
    writer.release()
    return path


def tracks(dev: Path, tmp: Path, long_webcam: Path, repeat: int, peer: bool) -> list[dict]:
    rows = []
    for path in (dev / WEBCAM, long_webcam, dev / LONG):
        command = liptrack("track", path, "-o", tmp / "t.json", "-q")
        ours, jit = built_and_jit(command, repeat)
        frames = len(json.loads((tmp / "t.json").read_text())["frames"])
        row = {"clip": path.name, "frames": frames}
        if peer:
            # This machine's speed drifts by the minute: each peer run sits between runs of
            # ours, and is compared with the runs on either side of it.
            for upsample in (1, 0):
                seconds = wall([sys.executable, "-c", PEER, str(path), str(upsample)])
                after = walls(command, repeat)
                row[f"dlib_up{upsample}_s"] = seconds
                row[f"speedup_up{upsample}"] = seconds / statistics.median(ours[-repeat:] + after)
                ours += after
        row["liptrack_s"], row["jit_s"] = statistics.median(ours), statistics.median(jit)
        # After the peer, so that the runs of ours are the ones beside its runs.
        row["both_ways_s"] = wall(liptrack("track", path, "-o", tmp / "t.json", "-q", "--both-ways"), repeat)
        rows.append(row)
        print(
            f"  track {path.name}: {row['liptrack_s']:.2f} s"
            + (f", dlib {row['dlib_up1_s']:.1f} s" if peer else "")
        )
    return rows


def breakdown(dev: Path, tmp: Path) -> dict:
    out = {}
    for clip in (WEBCAM, LONG):
        text = subprocess.run(
            [sys.executable, "-c", BREAKDOWN, str(dev / clip), str(tmp / "b.json")],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        values = next(line for line in text.splitlines() if line.startswith("BREAKDOWN")).split()[1:]
        frames, seconds, loops = int(values[0]), [float(v) for v in values[1:-1]], values[-1]
        out[Path(clip).name] = {"frames": frames, "loops": loops, **dict(zip(PARTS, seconds, strict=True))}
    return out


def loops_per_frame(clip: Path) -> dict | None:
    """The chain and the loop frame for frame with the built loops and with the JIT's, in one
    process (LOOPS_PER_FRAME); None where the loops are not built."""
    text = subprocess.run(
        [sys.executable, "-c", LOOPS_PER_FRAME, str(clip)], capture_output=True, text=True, check=True
    ).stdout
    values = next(line for line in text.splitlines() if line.startswith("PERFRAME")).split()[1:]
    if values == ["none"]:
        return None
    return {"frames": int(values[0]), "built_s": float(values[1]), "jit_s": float(values[2])}


def batch(dev: Path, tmp: Path, rounds: int) -> dict:
    """The 18-clip batch with --jobs 1, --jobs 2 and on a 2-worker local Dask cluster, in
    ``rounds`` rounds of the three (the machine's speed drifts by the minute: one run of each
    can be a third apart from the next): each run's wall time, their medians, and the
    ratios of the medians."""
    clips = sorted((dev / "clips").glob("*.mp4")) + [
        dev / GRID,
        dev / "grid_lbax4n.mpg",
        dev / "tpsmm_driving.mp4",
    ]
    listing = tmp / "takes.txt"
    listing.write_text("\n".join(map(str, clips)) + "\n")
    common = ["bake", listing, "--out", ".usdc", "--out", ".fap", "-q", "--force"]
    import dask
    from distributed import LocalCluster

    runs = {"jobs1": [], "jobs2": [], "cluster": []}
    starts = []
    for k in range(rounds):
        for jobs in (1, 2):
            runs[f"jobs{jobs}"] += walls(liptrack(*common, "--out-dir", tmp / f"jobs{jobs}", "--jobs", jobs))
        start = time.perf_counter()
        # Workers as the README starts them: without Dask's sampling profiler, which stops a
        # take every 10 ms to walk its Python stack (a few % of a take's time). Started for
        # each round and closed after it, so that its idle processes never share the
        # machine with the local runs.
        with (
            dask.config.set({"distributed.worker.profile.enabled": False}),
            LocalCluster(
                n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
            ) as cluster,
        ):
            starts.append(time.perf_counter() - start)
            address = cluster.scheduler_address
            runs["cluster"] += walls(liptrack(*common, "--out-dir", tmp / "cluster", "--cluster", address))
        print(
            f"  batch, round {k + 1} of {rounds}: --jobs 1 {runs['jobs1'][-1]:.1f} s, "
            f"--jobs 2 {runs['jobs2'][-1]:.1f} s, 2-worker cluster {runs['cluster'][-1]:.1f} s"
        )
    same = all(
        (tmp / "cluster" / f"{c.stem}.fap").read_bytes() == (tmp / "jobs1" / f"{c.stem}.fap").read_bytes()
        for c in clips
    )
    out = {"takes": len(clips), "rounds": rounds, "runs": runs, "same_outputs": same}
    for name, times in runs.items():
        out[f"{name}_s"] = statistics.median(times)
    out["cluster_start_s"] = statistics.median(starts)
    out["speedup_jobs2"] = out["jobs1_s"] / out["jobs2_s"]
    out["cluster_vs_jobs2"] = out["cluster_s"] / out["jobs2_s"] - 1.0
    # Round by round, the runs minutes apart rather than the medians of different minutes.
    out["speedup_by_round"] = [a / b for a, b in zip(runs["jobs1"], runs["jobs2"], strict=True)]
    out["cluster_by_round"] = [c / b - 1.0 for c, b in zip(runs["cluster"], runs["jobs2"], strict=True)]
    return out


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    ax = axes[0]
    names = list(result["breakdown"])
    left = [0.0] * len(names)
    for part in PARTS:
        values = [result["breakdown"][n][part] for n in names]
        ax.barh(names, values, left=left, label=part)
        left = [a + b for a, b in zip(left, values, strict=True)]
    ax.set_xlabel("seconds")
    ax.set_title("where a track's time goes (one process)")
    ax.legend(fontsize=8, loc="lower right")
    ax = axes[1]
    labels, values, colours = [], [], []
    for row in result["tracks"]:
        labels += [f"liptrack {row['clip'][:12]}"]
        values += [row["liptrack_s"]]
        colours += ["tab:blue"]
        if "dlib_up1_s" in row:
            labels += [f"dlib {row['clip'][:12]}"]
            values += [row["dlib_up1_s"]]
            colours += ["tab:grey"]
    ax.barh(labels, values, color=colours)
    ax.set_xscale("log")
    ax.set_xlabel("wall time of the command, seconds (log)")
    ax.set_title("liptrack track vs dlib on every frame")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def report(result: dict) -> str:
    lines = ["# The whole job: wall time as a user waits for it", ""]
    lines += [
        f"Machine: {os.cpu_count()} cores; each figure the median of {result['repeat']} fresh processes "
        "(liptrack track: of all its runs; each dlib run once, between runs of ours, and its x against "
        "the runs of ours on either side of it: the machine's speed drifts by the minute).",
        "",
    ]
    lines += [
        "| clip | frames | liptrack track | with numba's JIT loops | with --both-ways "
        "| dlib (upsampled once) "
        "| x | x, both ways | dlib (no upsampling) | x |"
    ]
    lines += ["|---|---|---|---|---|---|---|---|---|---|"]
    for r in result["tracks"]:
        peer = "- | - | - | - | -"
        if "dlib_up1_s" in r:
            both = r["dlib_up1_s"] / r["both_ways_s"]
            peer = f"{r['dlib_up1_s']:.1f} s | {r['speedup_up1']:.1f} | {both:.1f} | "
            peer += f"{r['dlib_up0_s']:.1f} s | {r['speedup_up0']:.1f}"
        lines.append(
            f"| {r['clip']} | {r['frames']} | {r['liptrack_s']:.2f} s | {r['jit_s']:.2f} s "
            f"| {r['both_ways_s']:.2f} s | {peer} |"
        )
    lines += [
        "",
        "Target: 15 times dlib's wall time, loop on (one look, the default). The tracker's loops: "
        f"{result.get('loops', '?')} (the JIT column: `LIPTRACK_LOOPS=jit`, numba's JIT as where they "
        "are not built, each run alternating with one of the built loops' first).",
        "",
    ]
    lines += ["| command | wall time | with numba's JIT loops | target |", "|---|---|---|---|"]
    lines.append(
        f"| `liptrack track {PHOTO}` | {result['photo_s']:.2f} s | {result['photo_jit_s']:.2f} s | 0.8 s |"
    )
    lines.append(
        f"| `liptrack bake {GRID} --out .usda --out .glb --out .fap` | {result['bake_s']:.2f} s "
        f"| {result['bake_jit_s']:.2f} s | 1.5 s |"
    )
    lines += [
        "",
        "## Where a track's time goes",
        "",
        "| clip | frames | " + " | ".join(PARTS) + " | ms a frame |",
    ]
    lines.append("|---|---|" + "---|" * (len(PARTS) + 1))
    for name, b in result["breakdown"].items():
        per_frame = 1e3 * (b["decoding"] + b["chain"] + b["loop"]) / b["frames"]
        cells = " | ".join(f"{b[p]:.2f}" for p in PARTS)
        lines.append(f"| {name} | {b['frames']} | {cells} | {per_frame:.1f} |")
    if result.get("per_frame"):
        p = result["per_frame"]
        lines += [
            "",
            f"Frame for frame, in one process (the {p['frames']}-frame clip's chain and loop, two trackers "
            "on the same frames, the loops swapped between blocks of 20 frames in alternating order): "
            f"built {p['built_s']:.2f} s, numba's JIT {p['jit_s']:.2f} s "
            f"({100 * (p['built_s'] / p['jit_s'] - 1):+.1f} %).",
        ]
    if "batch" in result:
        b = result["batch"]
        lines += ["", f"## A batch: the {b['takes']} dev clips to .usdc + .fap", ""]
        lines += [
            f"Wall time, the median of {b['rounds']} rounds of the three runs (each round's runs in turn).",
            "",
            "| run | wall time | each round | against --jobs 2 | each round |",
            "|---|---|---|---|---|",
        ]

        def each(values, fmt):
            return " / ".join(fmt.format(v) for v in values)

        lines.append(f"| --jobs 1 | {b['jobs1_s']:.1f} s | {each(b['runs']['jobs1'], '{:.1f}')} | | |")
        lines.append(
            f"| --jobs 2 | {b['jobs2_s']:.1f} s | {each(b['runs']['jobs2'], '{:.1f}')} | "
            f"{b['speedup_jobs2']:.2f} x faster than --jobs 1 (target 1.8) | "
            f"{each(b['speedup_by_round'], '{:.2f} x')} |"
        )
        by_round, cluster_runs = (
            each([100 * v for v in b["cluster_by_round"]], "{:+.1f} %"),
            each(b["runs"]["cluster"], "{:.1f}"),
        )
        lines.append(
            f"| 2-worker local Dask cluster | {b['cluster_s']:.1f} s | {cluster_runs} | "
            f"{100 * b['cluster_vs_jobs2']:+.1f} % (target within 15 %; the cluster's own start, "
            f"{b['cluster_start_s']:.1f} s, not counted) | {by_round} |"
        )
        lines.append("")
        lines.append(f"The cluster's outputs equal the local run's: {'yes' if b['same_outputs'] else 'NO'}.")
    lines += ["", "![breakdown and peer](job.png)", ""]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dev", default=str(ROOT.parent / "shared" / "data" / "dev"))
    ap.add_argument("--out", default=str(ROOT / "out" / "bench"))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-peer", action="store_true", help="skip dlib (minutes on the long clip)")
    ap.add_argument("--no-batch", action="store_true", help="skip the batch of 18 clips")
    args = ap.parse_args()
    dev, out = Path(args.dev), Path(args.out)
    if not dev.is_dir():
        print(f"benchmark_job: the development data folder {dev} is absent", file=sys.stderr)
        return 1
    peer = not args.no_peer
    if peer:
        try:
            import dlib  # noqa: F401
            import face_recognition_models  # noqa: F401
        except ImportError:
            print(
                "benchmark_job: no dlib peer (pip install -e '.[peer]'); measuring liptrack alone",
                file=sys.stderr,
            )
            peer = False
    out.mkdir(parents=True, exist_ok=True)
    result = {"repeat": args.repeat}
    with tempfile.TemporaryDirectory() as folder:
        tmp = Path(folder)
        # As installed: the bytecode pip writes at install (an editable checkout has none
        # where PYTHONDONTWRITEBYTECODE is set: a tenth of a second of compiling every run),
        # numba's cache, the rig cache and the disk cache.
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(ROOT / "liptrack")], check=True)
        wall(liptrack("track", dev / GRID, "-o", tmp / "warm.json", "-q"))
        long_webcam = looped(dev / WEBCAM, tmp)
        result["tracks"] = tracks(dev, tmp, long_webcam, args.repeat, peer)
        photo = liptrack("track", dev / PHOTO, "-o", tmp / "p.json", "-q")
        result["photo_s"], result["photo_jit_s"] = map(statistics.median, built_and_jit(photo, args.repeat))
        print(f"  one photo: {result['photo_s']:.2f} s")
        outs = [a for s in (".usda", ".glb", ".fap") for a in ("--out", tmp / f"grid{s}")]
        bake = liptrack("bake", dev / GRID, *outs, "-q")
        result["bake_s"], result["bake_jit_s"] = map(statistics.median, built_and_jit(bake, args.repeat))
        print(f"  bake GRID: {result['bake_s']:.2f} s")
        result["breakdown"] = breakdown(dev, tmp)
        result["per_frame"] = loops_per_frame(long_webcam)
        result["loops"] = {"built": "built ahead of time", "jit": "numba's JIT (not built)"}.get(
            next(iter(result["breakdown"].values()))["loops"], "interpreted"
        )
        if not args.no_batch:
            result["batch"] = batch(dev, tmp, args.repeat)
    (out / "job.json").write_text(json.dumps(result, indent=1) + "\n")
    plot(result, out / "job.png")
    (out / "job.md").write_text(report(result))
    print(report(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())

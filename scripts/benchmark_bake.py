"""Bake and export: writer speed per format, a whole bake of a dev clip, peak memory.

    python scripts/benchmark_bake.py [--dev ../shared/data/dev] [--out out/bench] [--repeat 5]

* Each writer with 1,000 frames of weights on the default rig (target: at most 50 ms per
  format, bpy-free).
* ``liptrack bake`` of the 75-frame GRID clip to USD, GLB and .fap, start to finish in a
  fresh process (target: under 3 s without bpy).
* Peak memory of that bake against the same footage eight times as long (target: peak
  memory independent of clip length: frames are streamed, never held).

Writes out/bench/bake.md.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from liptrack.io.export import Animation, write_csv, write_gltf, write_usd  # noqa: E402
from liptrack.io.fapfile import FAP_COUNT, FapStream, write_fap  # noqa: E402
from liptrack.io.trackfile import track_document, write_track  # noqa: E402
from liptrack.model.faps import FAP_NUMBERS  # noqa: E402
from liptrack.model.retarget import load_mapping  # noqa: E402
from liptrack.model.rig import load_rig  # noqa: E402

GRID = "grid_bbaf2n.mpg"
#: Runs a bake in this process and prints its peak resident memory (kB) and whether bpy was loaded.
MEASURED = """
import resource, sys, time
t0 = time.perf_counter()
from liptrack.app.cli import main
code = main(sys.argv[1:])
print("RESULT", code, time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
      "bpy" in sys.modules)
"""


def writers(repeat: int) -> dict[str, float]:
    """Best milliseconds to write 1,000 frames in each format."""
    rig = load_rig()
    mapping = load_mapping("default")
    rng = np.random.default_rng(0)
    weights = np.clip(rng.normal(0.2, 0.2, (1000, len(mapping.names))), 0, 1).astype(np.float32)
    anim = Animation(mapping.names, weights, 25.0)
    faps = rng.integers(-300, 300, (1000, FAP_COUNT)).astype(np.int32)
    mask = np.zeros(FAP_COUNT, bool)
    mask[[n - 1 for n in FAP_NUMBERS]] = True
    stream = FapStream("bench", 25.0, mask, faps * mask)
    points = {n: [180.0, 190.0] for n in ("corner_left", "corner_right", "outer_upper", "outer_lower")}
    points |= {"inner_upper": [180.0, 190.0], "inner_lower": [180.0, 191.0]}
    frames = [
        {
            "frame": i,
            "time": i / 25.0,
            "status": "tracked",
            "points": points,
            "faps": {
                str(n): int(v)
                for n, v in zip(FAP_NUMBERS, faps[i, [n - 1 for n in FAP_NUMBERS]], strict=True)
            },
            "weights": dict(zip(mapping.names, weights[i].tolist(), strict=True)),
        }
        for i in range(1000)
    ]
    document = track_document("bench", 360, 288, 25.0, frames)
    jobs = {
        ".usdc": lambda p: write_usd(p, rig, anim),
        ".usda": lambda p: write_usd(p, rig, anim),
        ".glb": lambda p: write_gltf(p, rig, anim),
        ".gltf": lambda p: write_gltf(p, rig, anim),
        ".fap": lambda p: write_fap(p, stream),
        ".csv": lambda p: write_csv(p, document),
        ".json": lambda p: write_track(p, document),
    }
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for suffix, job in jobs.items():
            best = np.inf
            for _ in range(repeat + 1):  # the first run pays the imports
                t0 = time.perf_counter()
                job(Path(tmp) / f"a{suffix}")
                best = min(best, (time.perf_counter() - t0) * 1e3)
            out[suffix] = (best, (Path(tmp) / f"a{suffix}").stat().st_size)
    return out


def measured_bake(video: Path, folder: Path) -> tuple[float, float, int, bool]:
    """Wall time of a fresh process (start to exit), the bake inside it, peak memory (MB),
    and whether bpy was imported."""
    args = ["bake", str(video), "-q", "--out", str(folder / "b.usdc"), "--out", str(folder / "b.glb")]
    args += ["--out", str(folder / "b.fap")]
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", MEASURED, *args], capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    line = next((x for x in proc.stdout.splitlines() if x.startswith("RESULT")), None)
    if proc.returncode or line is None:
        raise RuntimeError(proc.stderr[-1000:])
    _, code, inside, rss, bpy = line.split()
    return wall, float(inside), int(rss) // 1024, bpy == "True"


def long_clip(video: Path, times: int, path: Path) -> int:
    import cv2

    from liptrack.io.footage import open_footage

    footage = open_footage(video)
    frames = [f.image for f in footage]
    writer = cv2.VideoWriter(
        str(path), cv2.VideoWriter_fourcc(*"mp4v"), footage.fps, (footage.width, footage.height)
    )
    for _ in range(times):
        for image in frames:
            writer.write(image)
    writer.release()
    return len(frames) * times


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dev", default=str(ROOT.parent / "shared" / "data" / "dev"))
    ap.add_argument("--out", default=str(ROOT / "out" / "bench"))
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Bake and export",
        "",
        "## Writers: 1,000 frames on the default rig (15,955 vertices, 45 keys)",
        "",
    ]
    lines += ["| format | ms (best) | size | target ≤ 50 ms |", "|---|---|---|---|"]
    for suffix, (ms, size) in writers(args.repeat).items():
        lines.append(f"| {suffix} | {ms:.1f} | {size / 1024:.0f} KiB | {'met' if ms <= 50 else 'NOT met'} |")
    video = Path(args.dev) / GRID
    if video.exists():
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            runs = [measured_bake(video, folder) for _ in range(3)]
            wall, inside, rss, bpy = min(runs)
            lines += ["", f"## `liptrack bake {GRID}` to USD, GLB and .fap (75 frames)"]
            lines += [""]
            lines += [
                f"- start to finish in a fresh process: {wall:.2f} s (bake itself {inside:.2f} s; "
                f"best of 3); target < 3 s: {'met' if wall < 3 else 'NOT met'}",
                f"- bpy imported: {'yes' if bpy else 'no'}",
            ]
            n = long_clip(video, 8, folder / "long.mp4")
            _, long_inside, long_rss, _ = measured_bake(folder / "long.mp4", folder)
            lines += [
                "",
                "## Peak memory against clip length",
                "",
                "| clip | frames | bake s | peak RSS |",
                "|---|---|---|---|",
                f"| {GRID} | 75 | {inside:.2f} | {rss} MB |",
                f"| the same eight times | {n} | {long_inside:.2f} | {long_rss} MB |",
                "",
                f"Peak memory grows by {long_rss - rss} MB for {n - 75} more frames "
                f"({1024 * (long_rss - rss) / max(1, n - 75):.0f} kB a frame: the track and the "
                "animation, not the pictures).",
            ]
    else:
        lines += ["", f"(dev footage not found at {args.dev}: the bake rows are skipped)"]
    report = "\n".join(lines) + "\n"
    (out / "bake.md").write_text(report)
    print(report)
    print(json.dumps({"report": str(out / "bake.md")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

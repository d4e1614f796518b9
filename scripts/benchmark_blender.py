"""The Blender extension's targets: baking 1,000 frames onto shape keys, and a headless bake.

    python scripts/benchmark_blender.py [--dev ../shared/data/dev] [--out out/bench]

* The bake operator on a 1,000-frame track (45 shape keys of the default head), in a
  fresh Blender (the bpy module): target at most 0.1 s.
* ``scripts/bake.py`` on the 75-frame GRID clip, start to finish in a fresh process
  including the start of bpy: target at most 10 s.

Writes out/bench/blender.md.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

BAKE_1000 = r"""
import json, sys, time
import numpy as np
sys.path.insert(0, sys.argv[1] + "/addon")  # the extension, which is not installed
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
import liptrack_blender
liptrack_blender.register()
from liptrack_blender import adapters
scene = bpy.context.scene
bpy.ops.liptrack.add_rig()
head = scene.liptrack.target
names = [k.name for k in head.data.shape_keys.key_blocks[1:]]
rng = np.random.default_rng(0)
frames = [
    {"frame": i, "weights": dict(zip(names, rng.random(len(names)).round(4).tolist()))} for i in range(1000)
]
clip = bpy.data.movieclips.load(sys.argv[2])
scene.liptrack.clip = clip
adapters.store_document(clip, {"frames": frames, "width": clip.size[0], "height": clip.size[1]})
best = 1e9
for _ in range(5):
    t0 = time.perf_counter()
    assert bpy.ops.liptrack.bake() == {"FINISHED"}
    best = min(best, time.perf_counter() - t0)
print("RESULT", best)
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dev", default=str(ROOT.parent / "shared" / "data" / "dev"))
    ap.add_argument("--out", default=str(ROOT / "out" / "bench"))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from liptrack.io.footage import sample_clip

    proc = subprocess.run(
        [sys.executable, "-c", BAKE_1000, str(ROOT), str(sample_clip())], capture_output=True, text=True
    )
    line = next((x for x in proc.stdout.splitlines() if x.startswith("RESULT")), None)
    if line is None:
        print(proc.stderr[-2000:], file=sys.stderr)
        return 1
    bake_s = float(line.split()[1])
    lines = ["# The Blender extension", "", "| target | measured |", "|---|---|"]
    lines.append(
        f"| baking 1,000 frames onto 45 shape keys ≤ 0.1 s | {bake_s:.3f} s (best of 5): "
        f"{'met' if bake_s <= 0.1 else 'NOT met'} |"
    )
    grid = Path(args.dev) / "grid_bbaf2n.mpg"
    if grid.exists():
        best = None
        with tempfile.TemporaryDirectory() as tmp:
            for _ in range(3):
                t0 = time.perf_counter()
                run = subprocess.run(
                    [
                        sys.executable,
                        str(ROOT / "scripts" / "bake.py"),
                        "--clip",
                        str(grid),
                        "--out",
                        f"{tmp}/g.blend",
                    ],
                    capture_output=True,
                    text=True,
                )
                wall = time.perf_counter() - t0
                if run.returncode:
                    print(run.stderr[-2000:], file=sys.stderr)
                    return 1
                best = wall if best is None else min(best, wall)
        lines.append(
            f"| headless bake of the 75-frame GRID clip ≤ 10 s with the start of bpy | {best:.2f} s "
            f"(scripts/bake.py in a fresh process, best of 3): {'met' if best <= 10 else 'NOT met'} |"
        )
    report = "\n".join(lines) + "\n"
    (out / "blender.md").write_text(report)
    print(report)
    print(json.dumps({"report": str(out / "blender.md")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

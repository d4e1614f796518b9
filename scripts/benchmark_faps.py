"""Benchmark of the FAP layer: cost per frame, and agreement with the reference landmarker.

    python scripts/benchmark_faps.py [--dev ../shared/data/dev] [--out out/bench]

For each clip: the cost of calibration + conversion + filtering per frame, and on
the dev clips the main FAP channels over time next to the same channels computed
from the reference landmarker's points with the same calibration frames and the
same head-pose estimate (our face boxes), with their correlation per channel.
Writes out/bench/faps.md and faps_<clip>.png.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from liptrack.app.session import RunOptions, track_footage  # noqa: E402
from liptrack.io.footage import open_footage, sample_clip  # noqa: E402
from liptrack.model.faps import FAP_NUMBERS, add_faps  # noqa: E402

MAIN = (3, 51, 52, 53, 54, 59, 60)
CLIPS = ("grid_bbaf2n.mpg", "grid_lbax4n.mpg", "tpsmm_driving.mp4")


def fap_matrix(doc: dict, key: str = "faps") -> np.ndarray:
    return np.array([[f.get(key, {}).get(str(n), np.nan) for n in FAP_NUMBERS] for f in doc["frames"]], float)


def cost_per_frame(doc: dict, repeat: int = 20) -> float:
    best = np.inf
    for _ in range(repeat):
        d = copy.deepcopy(doc)
        t0 = time.perf_counter()
        add_faps(d)
        best = min(best, time.perf_counter() - t0)
    return best * 1e3 / len(doc["frames"])


def plot(path: Path, name: str, ours: np.ndarray, ref: np.ndarray, fps: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(len(ours)) / fps
    fig, axes = plt.subplots(len(MAIN), 1, figsize=(8, 1.4 * len(MAIN)), sharex=True, dpi=100)
    for ax, n in zip(axes, MAIN, strict=True):
        c = FAP_NUMBERS.index(n)
        ax.plot(t, ours[:, c], lw=1.2, label="liptrack")
        ax.plot(t, ref[:, c], lw=1.0, ls="--", label="reference landmarker")
        ax.set_ylabel(f"FAP {n}", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0].legend(fontsize=7, loc="upper right")
    axes[0].set_title(f"{name}: main FAP channels (FAPU), same calibration frames", fontsize=9)
    axes[-1].set_xlabel("seconds")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dev", default=str(ROOT.parent / "shared" / "data" / "dev"))
    ap.add_argument("--out", default=str(ROOT / "out" / "bench"))
    args = ap.parse_args()
    dev, out = Path(args.dev), Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    clips = [sample_clip()] + ([dev / c for c in CLIPS if (dev / c).exists()] if dev.is_dir() else [])
    lines = [
        "# FAP layer benchmark",
        "",
        "## Cost of calibration, conversion and filtering",
        "",
        "| clip | frames | ms per frame |",
        "|---|---|---|",
    ]
    agreement = []
    for path in clips:
        doc = track_footage(open_footage(path), RunOptions(animation=None)).document
        lines.append(f"| {path.name} | {len(doc['frames'])} | {cost_per_frame(doc):.4f} |")
        ref_path = dev / "reference" / (path.stem + ".dlib68.json")
        if not ref_path.exists():
            continue
        add_faps(doc)
        reference = json.loads(ref_path.read_text())
        reference["fps"] = doc["fps"]
        # The reference has no face box: give it ours, so both have the head's motion
        # removed the same way and only the lips' own motion is compared.
        for mine, theirs in zip(doc["frames"], reference["frames"], strict=True):
            for key in ("face", "head"):
                if key in mine:
                    theirs[key] = mine[key]
        first, last = doc["calibration"]["frames"]
        add_faps(reference, frame_range=(first, last))
        ours, ref = fap_matrix(doc), fap_matrix(reference)
        plot(out / f"faps_{path.stem}.png", path.name, ours, ref, doc["fps"])
        corr = {}
        for n in MAIN:
            c = FAP_NUMBERS.index(n)
            a, b = ours[:, c], ref[:, c]
            ok = np.isfinite(a) & np.isfinite(b)
            corr[n] = (
                float(np.corrcoef(a[ok], b[ok])[0, 1]) if a[ok].std() > 0 and b[ok].std() > 0 else np.nan
            )
        agreement.append((path.name, (first, last), corr))
    if agreement:
        lines += [
            "",
            "## Correlation with the reference landmarker's FAPs (same calibration frames)",
            "",
            "| clip | calibration | " + " | ".join(f"FAP {n}" for n in MAIN) + " |",
            "|---" * (len(MAIN) + 2) + "|",
        ]
        for name, (first, last), corr in agreement:
            lines.append(f"| {name} | {first}-{last} | " + " | ".join(f"{corr[n]:.2f}" for n in MAIN) + " |")
        lines += [""] + [f"![{n}](faps_{Path(n).stem}.png)" for n, *_ in agreement]
    report = "\n".join(lines) + "\n"
    (out / "faps.md").write_text(report)
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())

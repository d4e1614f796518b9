"""Benchmark of the forward chain: speed per stage on one core, accuracy on the dev data.

    python scripts/benchmark_tracker.py [--dev ../shared/data/dev] [--out out/bench] [--repeat 3]

Reports, per clip, the milliseconds per frame of every stage and the frames per
second of the whole chain (decoding timed separately), the six-point error on the
annotated photos in percent of the mouth width, and on the clips the median
distance to the reference landmarker in the same unit, with a plot of the error
per frame and a contact sheet of the worst frames, and that distance again on the clips
turned by a growing head roll, with and without the turned analysis region, and on the
clips altered as a camera, a codec or the light would (size, exposure, colour cast, noise,
compression, blur). Writes out/bench/report.md.
"""

from __future__ import annotations

import os

# One core, as the target says: set before numpy and OpenCV start their pools.
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

from liptrack.analysis.tracker import STAGES, Tracker, TrackerParams, compile_loops  # noqa: E402
from liptrack.bench.metrics import compare_tracks, point_errors, points_from_ibug68, read_pts  # noqa: E402
from liptrack.io.footage import open_footage, sample_clip  # noqa: E402
from liptrack.names import POINT_NAMES, TRACKED  # noqa: E402
from liptrack.viz.overlay import contact_sheet, mouth_closeup  # noqa: E402

CLIPS = ("grid_bbaf2n.mpg", "grid_lbax4n.mpg", "tpsmm_driving.mp4")


def _track_once(images, fps: float):
    """One run of a fresh tracker over ``images``: the results, each frame's time (s) and the
    mean per frame (ms), the face detector's share left out (it runs on a few frames: the
    chain's own cost is the figure; the detection's is its own column)."""
    tracker = Tracker(fps=fps)
    results, times = [], np.empty(len(images))
    for i, image in enumerate(images):
        t1 = time.perf_counter()
        results.append(tracker.track(image, i, i / fps))
        times[i] = time.perf_counter() - t1 - results[-1].timings.get("detection", 0.0) * 1e-3
    return results, times, float(times.mean() * 1e3)


def time_frames(clips, repeat: int):
    """Track each of ``clips`` ((images, fps) pairs) ``repeat`` times, the clips in turn in each
    round: a slow spell of a shared machine, which lasts seconds, then costs one run of each
    clip rather than every run of one. Per clip: the best run's results, its mean per frame,
    the mean over frames of each frame's fastest run (which leaves out most of what other
    tenants take: the same frames, the same work, so the fastest of a frame's runs is its
    cost undisturbed), and the best run's stages."""
    best = [None] * len(clips)
    fastest = [np.full(len(images), np.inf) for images, _ in clips]
    for _ in range(repeat):
        for k, (images, fps) in enumerate(clips):
            results, times, total = _track_once(images, fps)
            np.minimum(fastest[k], times, out=fastest[k])
            if best[k] is None or total < best[k][0]:
                best[k] = (total, results)
    out = []
    for (total, results), frame_best in zip(best, fastest, strict=True):
        stages = {s: float(np.mean([r.timings.get(s, 0.0) for r in results])) for s in STAGES}
        out.append((results, total, float(frame_best.mean() * 1e3), stages))
    return out


def decode(path: Path):
    """The clip's frames, decoded once, its decoding time per frame (ms) and its fps."""
    footage = open_footage(path)
    t0 = time.perf_counter()
    frames = list(footage)
    return frames, (time.perf_counter() - t0) * 1e3 / len(frames), footage.fps


#: HD footage: the dev clips enlarged (bicubic) so their faces are 440-700 pixels wide, as in
#: 1080p footage of a speaker; the chain must cost about what it does at their own size.
HD_ENLARGEMENT = 3


def _enlarged(image: np.ndarray, times: float = HD_ENLARGEMENT) -> np.ndarray:
    return cv2.resize(image, None, fx=times, fy=times, interpolation=cv2.INTER_CUBIC)


#: Head roll robustness: each dev clip turned about the frame's centre by an angle growing
#: from 0 to these (degrees) over the clip, the reference's points turned with it.
ROLL_RAMPS = (25.0, -25.0)


def _scored(frames, reference, alter, moves, params: TrackerParams) -> tuple[float, int]:
    """Median point distance (% of mouth width) and lost frames of the tracker on ``frames``
    altered by ``alter(index, image)``, against the reference's points moved with them by
    ``moves[index]`` (a 2x3 affine map)."""
    tracker = Tracker(params)
    track = [tracker.track(alter(f.index, f.image), f.index).to_json() for f in frames]
    moved = {"frames": []}
    for f in reference["frames"]:
        if f.get("points") and f["frame"] < len(moves):
            m = moves[f["frame"]]
            pts = {n: (m @ np.array([x, y, 1.0])).tolist() for n, (x, y) in f["points"].items()}
            moved["frames"].append({**f, "points": pts})
    cmp = compare_tracks({"frames": track}, moved)
    return float(np.nanmedian(cmp["errors"])), len(cmp["lost"])


def rolled_errors(frames, reference, degrees: float, params: TrackerParams) -> float:
    """Median point distance (% of mouth width) on ``frames`` rolled by a ramp to ``degrees``."""
    h, w = frames[0].image.shape[:2]
    last = max(1, len(frames) - 1)
    turns = [cv2.getRotationMatrix2D((w / 2, h / 2), degrees * i / last, 1.0) for i in range(len(frames))]

    def roll(index, image):
        return cv2.warpAffine(image, turns[index], (w, h), borderMode=cv2.BORDER_REFLECT)

    return _scored(frames, reference, roll, turns, params)[0]


def _jpeg(image: np.ndarray, quality: int) -> np.ndarray:
    return cv2.imdecode(cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])[1], cv2.IMREAD_COLOR)


def _hd_noisy(image: np.ndarray, rng) -> np.ndarray:
    """Enlarged to HD, with noise at that size (a sensor's, which the reduction to the working
    scale must average, not alias)."""
    large = _enlarged(image)
    return np.clip(large + rng.normal(0.0, 10.0, large.shape), 0, 255).astype(np.uint8)


def _shifted(image: np.ndarray, bgr) -> np.ndarray:
    return np.clip(image.astype(np.int16) + np.array(bgr, np.int16), 0, 255).astype(np.uint8)


#: Harder footage: each dev clip altered as a camera, a codec or the light would, the
#: reference's points scaled with the frame. (name, scale of the frame, alteration; noise
#: from a seeded generator, so every run scores the same frames.)
ALTERATIONS = (
    ("half size", 0.5, lambda f, rng: cv2.resize(f, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)),
    ("double size", 2.0, lambda f, rng: cv2.resize(f, None, fx=2.0, fy=2.0, interpolation=cv2.INTER_CUBIC)),
    ("half exposure", 1.0, lambda f, rng: (f * 0.5).astype(np.uint8)),
    ("gamma 0.6 (brighter)", 1.0, lambda f, rng: (255.0 * (f / 255.0) ** 0.6).astype(np.uint8)),
    ("warm cast (R +20, B -20)", 1.0, lambda f, rng: _shifted(f, (-20, 0, 20))),
    ("cool cast (R -15, B +25)", 1.0, lambda f, rng: _shifted(f, (25, 0, -15))),
    (
        "noise (sigma 8)",
        1.0,
        lambda f, rng: np.clip(f + rng.normal(0.0, 8.0, f.shape), 0, 255).astype(np.uint8),
    ),
    ("JPEG quality 20", 1.0, lambda f, rng: _jpeg(f, 20)),
    ("blur (sigma 1.5)", 1.0, lambda f, rng: cv2.GaussianBlur(f, (0, 0), 1.5)),
    (f"HD: {HD_ENLARGEMENT} times the size, sensor noise (sigma 10)", float(HD_ENLARGEMENT), _hd_noisy),
)


def altered_errors(frames, reference, scale: float, alter) -> tuple[float, int]:
    """Median point distance (% of mouth width) and lost frames on ``frames`` altered by
    ``alter`` (the frame scaled by ``scale``: pixel centres stay on pixel centres)."""
    rng = np.random.default_rng(0)
    offset = 0.5 * scale - 0.5
    scaling = np.array([[scale, 0.0, offset], [0.0, scale, offset]])
    moves = [scaling] * len(frames)
    return _scored(frames, reference, lambda _, image: alter(image, rng), moves, TrackerParams())


def worst_frames_sheet(frames, results, errors, reference, count=6):
    order = np.argsort(-np.nan_to_num(errors, nan=1e9))[:count]
    row = []
    for i in order:
        ref = reference["frames"][i]
        truth = ref["points"] if ref.get("status") in TRACKED else None
        row.append((f"#{i} {errors[i]:.1f}%", mouth_closeup(frames[i].image, results[i], truth)))
    return contact_sheet([row[:3], row[3:]], cell_height=200)


def plot_errors(path: Path, series: dict[str, np.ndarray]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.2), dpi=100)
    for name, e in series.items():
        ax.plot(e, label=name, lw=1)
    ax.axhline(6, color="k", ls="--", lw=0.8, label="target 6 %")
    ax.set_xlabel("frame")
    ax.set_ylabel("median point distance (% mouth width)")
    ax.set_ylim(0, 40)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dev", default=str(ROOT.parent / "shared" / "data" / "dev"))
    ap.add_argument("--out", default=str(ROOT / "out" / "bench"))
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    # The chain's loops compiled, as a track of three frames or more runs them (the same
    # numbers); interpreted, GRID reads 20-25 ms a frame instead of about 2.
    compile_loops()
    dev, out = Path(args.dev), Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Tracker benchmark",
        "",
        f"One core (cv2.setNumThreads(1), one BLAS thread); {args.repeat} runs over frames decoded",
        "beforehand, the clips in turn in each round.",
        "Stages and `chain`: the best run. `chain, per-frame best`: the mean over frames of each frame's",
        "fastest run, which leaves out most of what other tenants of a shared machine take (there the",
        "same code varies by 20-50 % between runs). `chain` leaves out the face detector (its own",
        "column, amortised over the frames: it runs on the first frame, every 25th and after a loss).",
        "Target: at most 2.5 ms per frame on the GRID clips, decoding and detection apart.",
        "",
    ]
    lines += [
        "## Speed (ms per frame)",
        "",
        "| clip | size | decode | "
        + " | ".join(STAGES)
        + " | chain | chain, per-frame best | chain fps | lost |",
        "|---" * (len(STAGES) + 7) + "|",
    ]
    clips = [sample_clip()] + ([dev / c for c in CLIPS if (dev / c).exists()] if dev.is_dir() else [])
    if not dev.is_dir():
        print(f"note: {dev} is absent; only the carphone clip is measured", file=sys.stderr)
    accuracy, series, rolls, altered, grid_ms = [], {}, [], [], []
    decoded = [decode(path) for path in clips]
    timed = time_frames([([f.image for f in frames], fps) for frames, _, fps in decoded], args.repeat)
    for path, (frames, decode_ms, _), (results, total, undisturbed, stages) in zip(
        clips, decoded, timed, strict=True
    ):
        if path.name.startswith("grid_"):
            grid_ms.append(undisturbed)
        h, w = frames[0].image.shape[:2]
        lost = sum(not r.tracked for r in results)
        lines.append(
            f"| {path.name} | {w}x{h} | {decode_ms:.2f} | "
            + " | ".join(f"{stages[s]:.3f}" for s in STAGES)
            + f" | {total:.2f} | {undisturbed:.2f} | {1000 / undisturbed:.0f} | {lost} |"
        )
        ref_path = dev / "reference" / (path.stem + ".dlib68.json")
        if ref_path.exists():
            reference = json.loads(ref_path.read_text())
            cmp = compare_tracks({"frames": [r.to_json() for r in results]}, reference)
            per_frame = np.nanmedian(cmp["errors"], axis=1)
            series[path.stem] = per_frame
            accuracy.append(
                (
                    path.name,
                    np.nanmedian(cmp["errors"]),
                    np.nanmedian(cmp["errors"], axis=0),
                    len(cmp["lost"]),
                )
            )
            cv2.imwrite(
                str(out / f"worst_{path.stem}.png"), worst_frames_sheet(frames, results, per_frame, reference)
            )
            altered.append(
                (
                    path.name,
                    [altered_errors(frames, reference, scale, alter) for _, scale, alter in ALTERATIONS],
                )
            )
            level_only = TrackerParams(turn_above=90.0)
            rolls.append(
                (
                    path.name,
                    [
                        (
                            rolled_errors(frames, reference, d, TrackerParams()),
                            rolled_errors(frames, reference, d, level_only),
                        )
                        for d in ROLL_RAMPS
                    ],
                )
            )
    hd = [p for p in clips if p.name in CLIPS]
    if hd:
        lines += [
            "",
            f"### HD footage: the dev clips enlarged {HD_ENLARGEMENT} times",
            "",
            "Lucas-Kanade's grey windows and the region of interest are reduced by halvings to the",
            "face's working size, so the chain should cost about what it does at the clips' own size.",
            "",
            "| clip | size | framing | chain | chain, per-frame best | chain fps | lost |",
            "|---" * 7 + "|",
        ]
        for path in hd:
            footage = open_footage(path)
            images = [_enlarged(f.image) for f in footage]
            # One clip at a time (the three together would hold a gigabyte of frames).
            ((results, total, undisturbed, stages),) = time_frames(
                [(images, footage.fps)], max(1, args.repeat // 2)
            )
            h, w = images[0].shape[:2]
            lost = sum(not r.tracked for r in results)
            lines.append(
                f"| {path.name} | {w}x{h} | {stages['framing']:.3f} | {total:.2f} | {undisturbed:.2f} "
                f"| {1000 / undisturbed:.0f} | {lost} |"
            )
    if grid_ms:
        lines += [
            "",
            "Target: at most 2.5 ms per frame on the GRID clips, decoding and detection apart "
            f"(per-frame best here: {max(grid_ms):.2f} ms at most): "
            + ("met." if max(grid_ms) <= 2.5 else "NOT met."),
        ]
    if accuracy:
        lines += [
            "",
            "## Agreement with the reference landmarker (median distance, % of mouth width)",
            "",
            "| clip | all points | " + " | ".join(POINT_NAMES) + " | lost |",
            "|---" * 9 + "|",
        ]
        for name, med, per_point, lost in accuracy:
            lines.append(
                f"| {name} | {med:.2f} | " + " | ".join(f"{v:.1f}" for v in per_point) + f" | {lost} |"
            )
        met = all(med <= 6.0 for _, med, _, _ in accuracy) and not any(
            lost for name, _, _, lost in accuracy if name.startswith("grid_")
        )
        lines += [
            "",
            "Target: at most 6 % on every clip, no lost frame on the GRID clips: "
            + ("met." if met else "NOT met."),
        ]
        lines += [
            "",
            "## A rolling head (median distance, % of mouth width)",
            "",
            "Each clip turned about the frame's centre by a roll growing over the clip to the angle given, "
            "tracked with the region turned level with the head's roll (the default) and without.",
            "",
            "| clip | " + " | ".join(f"to {d:+.0f} deg: turned / level" for d in ROLL_RAMPS) + " |",
            "|---" * (len(ROLL_RAMPS) + 1) + "|",
        ]
        for name, pairs in rolls:
            lines.append(f"| {name} | " + " | ".join(f"{a:.1f} / {b:.1f}" for a, b in pairs) + " |")
        lines += [
            "",
            "## Harder footage (median distance, % of mouth width / lost frames)",
            "",
            "Each clip altered as a camera, a codec or the light would (the reference scaled with the "
            "frame); `as is` from the table above.",
            "",
            "| alteration | " + " | ".join(name for name, *_ in altered) + " |",
            "|---" * (len(altered) + 1) + "|",
            "| as is | " + " | ".join(f"{med:.1f} / {lost}" for _, med, _, lost in accuracy) + " |",
        ]
        for i, (label, *_) in enumerate(ALTERATIONS):
            lines.append(
                f"| {label} | " + " | ".join(f"{errs[i][0]:.1f} / {errs[i][1]}" for _, errs in altered) + " |"
            )
        plot_errors(out / "error_per_frame.png", series)
        lines += ["", "![error per frame](error_per_frame.png)", ""]
        lines += [f"![worst frames of {n}](worst_{Path(n).stem}.png)" for n, *_ in accuracy]
    photos = sorted(dev.glob("300w_*.jpg")) if dev.is_dir() else []
    if photos:
        lines += [
            "",
            "## Six-point error on the annotated photos (% of mouth width)",
            "",
            "| photo | mean | " + " | ".join(POINT_NAMES) + " |",
            "|---" * 8 + "|",
        ]
        cells, means = [], []
        for p in photos:
            image = cv2.imread(str(p))
            result = Tracker().track(image)
            truth = points_from_ibug68(read_pts(p.with_suffix(".pts")))
            if not result.tracked:
                lines.append(f"| {p.name} | lost: {result.reason} |" + " |" * 6)
                continue
            e = point_errors(result.points, truth)
            means.append(np.mean(list(e.values())))
            lines.append(
                f"| {p.name} | {means[-1]:.1f} | " + " | ".join(f"{e[n]:.1f}" for n in POINT_NAMES) + " |"
            )
            cells.append(
                (f"{p.stem[-12:]} {means[-1]:.1f}%", mouth_closeup(image, result, truth, height=240))
            )
        if means:
            lines.append(f"| **all photos** | **{np.mean(means):.1f}** |" + " |" * 6)
        if cells:
            cv2.imwrite(str(out / "photos.png"), contact_sheet([cells], cell_height=240))
            lines += ["", "![photos](photos.png)"]
    report = "\n".join(lines) + "\n"
    (out / "report.md").write_text(report)
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())

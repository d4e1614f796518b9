"""The feedback loop off against on: injected failures, clean renders, real footage, cost.

    python scripts/benchmark_feedback.py [--clips out/synthetic] [--dev ../shared/data/dev]
                                         [--out out/bench] [--repeat 3]

* Injected failures (liptrack.bench.synthetic.FAILURES) painted on the clean render: a
  highlight on the lower lip, a beard-coloured patch at a corner, teeth with a dark gap
  in the open mouth, a hand over a corner for half a second. Mean control-point error
  and the points beyond 10 % of the mouth width, loop off and on (target: at least 50 %
  fewer such points with the loop on).
* Clean renders (every condition of liptrack.bench.synthetic.CONDITIONS) and the dev clips
  against the reference landmarker: the loop must not make things worse (mean within
  0.3 % of the mouth width, median agreement not lower).
* Cost per frame of the loop on the GRID clips (target: at most 1 ms), one core.

Each clip is tracked once; the loop runs on copies of the same results, so off and on
differ by the loop alone. Writes out/bench/feedback.md with a plot and contact sheets
of corrected frames (magenta: corrected points, ring: where the tracker had them).
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import copy  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

from liptrack.analysis.tracker import Tracker, compile_loops  # noqa: E402
from liptrack.atomic import atomic_path  # noqa: E402
from liptrack.bench.metrics import point_errors  # noqa: E402
from liptrack.bench.synthetic import CONDITIONS, FAILURES, inject_failure, render  # noqa: E402
from liptrack.io.footage import open_footage  # noqa: E402
from liptrack.loop.feedback import FeedbackLoop  # noqa: E402
from liptrack.names import POINT_NAMES  # noqa: E402
from liptrack.viz.overlay import contact_sheet, mouth_closeup, off_on_plot  # noqa: E402

DEV_CLIPS = ("grid_bbaf2n.mpg", "grid_lbax4n.mpg", "tpsmm_driving.mp4")
#: The loop must remove at least this share of the bad points (%; issue 19: "keep >= 50 % fewer").
FEWER = 50


def injected_clip(clips: Path, failure: str) -> tuple[Path, Path]:
    """The clean render with ``failure`` painted on (cached next to it)."""
    video, truth_path = clips / f"failure_{failure}.mp4", clips / "clean.truth.json"
    if not video.exists():
        truth = json.loads(truth_path.read_text())
        footage = open_footage(clips / "clean.mp4")
        with atomic_path(video) as tmp:
            writer = cv2.VideoWriter(
                tmp, cv2.VideoWriter_fourcc(*"mp4v"), footage.fps, (footage.width, footage.height)
            )
            for frame in footage:
                writer.write(inject_failure(frame.image, truth["frames"][frame.index], failure, frame.index))
            writer.release()
    return video, truth_path


def run(video: Path):
    """Track once; then the loop over copies: (images, results off, results on, loop)."""
    footage = open_footage(video)
    tracker = Tracker(fps=footage.fps)
    images, off = [], []
    for frame in footage:
        images.append(frame.image)
        off.append(tracker.track(frame.image, frame.index, frame.time))
    loop = FeedbackLoop(footage.width, footage.height)
    on = []
    for image, result in zip(images, off, strict=True):
        on += [r for _, r in loop.push(image, copy.deepcopy(result))]
    on += [r for _, r in loop.finish()]
    return images, off, on, loop


def errors(results, reference: dict, skip_occluded: bool = True) -> np.ndarray:
    """(F, 6) errors in % of the mouth width against a track document (NaN: not scored)."""
    ref = {f["frame"]: f for f in reference["frames"] if f.get("points")}
    rows = []
    for r in results:
        f = ref.get(r.frame)
        if f is None or not r.tracked:
            continue
        e = point_errors(r.points, f["points"])
        hidden = set(f.get("occluded", [])) if skip_occluded else set()
        rows.append([np.nan if n in hidden else e[n] for n in POINT_NAMES])
    return np.array(rows, float).reshape(-1, len(POINT_NAMES))


def corrected_sheet(images, results, count=6) -> np.ndarray | None:
    picked = [r for r in results if r.status == "corrected"]
    if not picked:
        return None
    picked = [picked[i] for i in np.linspace(0, len(picked) - 1, min(count, len(picked))).round().astype(int)]
    cells = []
    for r in picked:
        pic = mouth_closeup(
            images[r.frame], r, corrected={ch.point for ch in r.feedback if ch.action != "kept"}
        )
        actions = ", ".join(f"{ch.point} {ch.action}" for ch in r.feedback if ch.action != "kept")
        cells.append((f"{r.frame}: {actions}", pic))
    return contact_sheet([cells[:3], cells[3:]], cell_height=200)


def loop_costs(clips, repeat: int) -> list[tuple[float, float]]:
    """Per clip ((images, results off) pairs): milliseconds per frame of the loop's check
    (median over the checked frames of each frame's fastest run) and of its set-up (rig,
    model, camera alignment) once, the best of ``repeat`` runs. The clips run in turn in each
    round, so a slow spell of a shared machine (seconds long) costs one run of each clip
    rather than every run of one."""
    fastest = [np.full(len(images), np.inf) for images, _ in clips]
    setup = [np.inf] * len(clips)
    for _ in range(repeat):
        for k, (images, off) in enumerate(clips):
            t0 = time.perf_counter()
            loop = FeedbackLoop(images[0].shape[1], images[0].shape[0])
            setup[k] = min(setup[k], (time.perf_counter() - t0) * 1e3)
            for i, (image, result) in enumerate(zip(images, off, strict=True)):
                result = copy.deepcopy(result)
                t0 = time.perf_counter()
                loop.push(image, result)
                fastest[k][i] = min(fastest[k][i], (time.perf_counter() - t0) * 1e3)
            loop.finish()
    out = []
    for (_, off), frame_best, once in zip(clips, fastest, setup, strict=True):
        checked = [t for t, r in zip(frame_best, off, strict=True) if r.tracked][12:]  # after the neutral
        out.append((float(np.median(checked)), once))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", default=str(ROOT / "out" / "synthetic"))
    ap.add_argument("--dev", default=str(ROOT.parent / "shared" / "data" / "dev"))
    ap.add_argument("--out", default=str(ROOT / "out" / "bench"))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    # The chain's loops compiled, as a track runs them (the same numbers; interpreted, the
    # loop costs GRID 2.5 ms a checked frame instead of 1.0).
    compile_loops()
    clips, dev, out = Path(args.clips), Path(args.dev), Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not (clips / "clean.mp4").exists():
        for name in CONDITIONS:
            render(name, clips)
    lines = ["# The feedback loop: off against on", ""]

    lines += [
        "## Injected failures (on the clean render)",
        "",
        "Errors in % of the mouth width, every point scored (a hidden point still has a place).",
        "",
        "| failure | mean off | mean on | > 10 % off | > 10 % on | fewer | frames corrected |",
        "|---|---|---|---|---|---|---|",
    ]
    bars, pictures, total, seen = [], [], [0, 0], [0, 0]
    for failure in FAILURES:
        video, truth_path = injected_clip(clips, failure)
        truth = json.loads(truth_path.read_text())
        images, off, on, _ = run(video)
        e_off, e_on = errors(off, truth, skip_occluded=False), errors(on, truth, skip_occluded=False)
        n_off, n_on = int(np.nansum(e_off > 10)), int(np.nansum(e_on > 10))
        total[0] += n_off
        total[1] += n_on
        # The same without the points the render itself hides (the truth's "occluded": the
        # rig's corner vertices behind its own lower lip on the widest-open frames), which the
        # clean renders' table below leaves out: bad alike with and without a failure or the loop.
        seen[0] += int(np.nansum(errors(off, truth) > 10))
        seen[1] += int(np.nansum(errors(on, truth) > 10))
        fewer = 100.0 * (1 - n_on / n_off) if n_off else 0.0
        corrected = sum(r.status == "corrected" for r in on)
        lines.append(
            f"| {failure} | {np.nanmean(e_off):.2f} | {np.nanmean(e_on):.2f} | {n_off} | {n_on} | "
            f"{fewer:.0f} % | {corrected} |"
        )
        bars.append((failure, n_off, n_on))
        sheet = corrected_sheet(images, on)
        if sheet is not None:
            cv2.imwrite(str(out / f"feedback_{failure}.png"), sheet)
            pictures.append(f"### {failure}\n\n![{failure}](feedback_{failure}.png)\n")
    fewer = 100.0 * (1 - total[1] / total[0]) if total[0] else 0.0
    verdict = "met" if fewer >= FEWER else "NOT met"
    lines += [
        "",
        f"All failures: {total[0]} -> {total[1]} points beyond 10 %, {fewer:.0f} % fewer "
        f"(target ≥ {FEWER} %: {verdict}). Without the points the clean render itself hides "
        f"(as the clean renders' table scores): {seen[0]} -> {seen[1]}, "
        f"{100.0 * (1 - seen[1] / seen[0]) if seen[0] else 0.0:.0f} % fewer.",
        "",
    ]
    off_on_plot(bars, out / "feedback_failures.png", "points beyond 10 % of the mouth width")
    lines += ["![points beyond 10 %](feedback_failures.png)", ""]

    lines += [
        "## Clean renders: never worse",
        "",
        "| condition | mean off | mean on | change | > 10 % off | > 10 % on | within 0.3 % |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in CONDITIONS:
        video, truth_path = clips / f"{name}.mp4", clips / f"{name}.truth.json"
        if not video.exists():
            continue
        truth = json.loads(truth_path.read_text())
        _, off, on, _ = run(video)
        e_off, e_on = errors(off, truth), errors(on, truth)
        change = np.nanmean(e_on) - np.nanmean(e_off)
        lines.append(
            f"| {name} | {np.nanmean(e_off):.2f} | {np.nanmean(e_on):.2f} | {change:+.2f} | "
            f"{int(np.nansum(e_off > 10))} | {int(np.nansum(e_on > 10))} | "
            f"{'yes' if change <= 0.3 else 'NO'} |"
        )

    if dev.is_dir():
        lines += [
            "",
            "## Dev footage against the reference landmarker (dlib): never worse",
            "",
            "| clip | median off | median on | mean off | mean on | frames corrected | loop ms/frame "
            "| set-up ms | notes |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        runs = []
        for clip in DEV_CLIPS:
            video = dev / clip
            reference = dev / "reference" / f"{Path(clip).stem}.dlib68.json"
            if video.exists() and reference.exists():
                runs.append((clip, json.loads(reference.read_text()), *run(video)))
        timed = [(images, off) for clip, _, images, off, _, _ in runs if clip.startswith("grid")]
        costs = iter(loop_costs(timed, args.repeat))
        for clip, ref, _images, off, on, loop in runs:
            e_off, e_on = errors(off, ref), errors(on, ref)
            cost, setup = next(costs) if clip.startswith("grid") else (np.nan, np.nan)
            notes = "; ".join(loop.describe().get("notes", [])) or "-"
            lines.append(
                f"| {clip} | {np.nanmedian(e_off):.2f} | {np.nanmedian(e_on):.2f} | "
                f"{np.nanmean(e_off):.2f} | "
                f"{np.nanmean(e_on):.2f} | {sum(r.status == 'corrected' for r in on)} | "
                + (f"{cost:.2f}" if np.isfinite(cost) else "-")
                + " | "
                + (f"{setup:.0f}" if np.isfinite(setup) else "-")
                + f" | {notes} |"
            )
        lines += [
            "",
            "Cost target: at most 1 ms per frame on the GRID clips "
            "(median over the checked frames, one core).",
        ]
    else:
        lines += ["", f"(dev footage not found at {dev}: real-footage rows skipped)"]
    lines += ["", "## Corrected frames", ""] + pictures
    report = "\n".join(lines) + "\n"
    (out / "feedback.md").write_text(report)
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())

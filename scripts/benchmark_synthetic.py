"""The whole chain against exact ground truth, per condition, on the rendered clips.

    python scripts/benchmark_synthetic.py [--clips out/synthetic] [--render] [--samples 8]
                                          [--dev ../shared/data/dev] [--out out/bench]

For each condition of liptrack.bench.synthetic.CONDITIONS (rendering it first with
scripts/render_synthetic.py when --render is given or the clip is missing):
mean and 95th-percentile error of each control point in % of the mouth width,
the fraction of points beyond 10 %, and the FAP error (RMS, FAPU) per channel,
with a picture of the worst frames. The corners are scored where the chain finds the line's
ends (CornerParams.reported_inward and reported_down at 0): the rig's feature points 8.3 and
8.4 are its mesh's corner vertices, about 3 % of the mouth's width outside those ends, not
where annotators put a person's commissure (see TUNING.md). Also the LUX hue statistics of lips, skin
and cavity in the renders next to the dev photos'. Writes out/bench/synthetic.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from liptrack.analysis.lux import lux  # noqa: E402
from liptrack.analysis.tracker import TrackerParams  # noqa: E402
from liptrack.app.session import RunOptions, track_footage  # noqa: E402
from liptrack.bench.metrics import compare_tracks, read_pts  # noqa: E402
from liptrack.bench.synthetic import CONDITIONS, render  # noqa: E402
from liptrack.io.footage import open_footage  # noqa: E402
from liptrack.names import POINT_NAMES  # noqa: E402
from liptrack.viz.overlay import contact_sheet, mouth_closeup  # noqa: E402

MAIN_FAPS = (3, 51, 52, 53, 54)
TARGETS = {"clean": 3.0, "lamp_switch": 6.0, "side_light": 6.0}
AT_THE_LINE = TrackerParams(corners=replace(TrackerParams().corners, reported_inward=0.0, reported_down=0.0))


def evaluate(video: Path, truth_path: Path):
    truth = json.loads(truth_path.read_text())
    run = track_footage(open_footage(video), RunOptions(tracker=AT_THE_LINE))
    doc = run.document
    cmp = compare_tracks(doc, truth)
    errors = cmp["errors"]
    # Occluded truth points are not scored.
    for row, f in enumerate(truth["frames"]):
        for name in f.get("occluded", []):
            errors[row, POINT_NAMES.index(name)] = np.nan
    fap_rms = {}
    for n in MAIN_FAPS:
        ours = np.array([f["faps"].get(str(n), 0) for f in doc["frames"]], float)
        real = np.array([f["faps"].get(str(n), 0) for f in truth["frames"]], float)
        fap_rms[n] = float(np.sqrt(np.mean((ours - real) ** 2)))
    return run, truth, errors, fap_rms, len(cmp["lost"])


def worst_frames(video: Path, run, truth, errors, count=4) -> np.ndarray:
    per_frame = np.nanmean(errors, axis=1)
    order = np.argsort(-np.nan_to_num(per_frame, nan=1e9))[:count]
    images = {f.index: f.image for f in open_footage(video) if f.index in set(order.tolist())}
    cells = []
    for i in order:
        closeup = mouth_closeup(images[i], run.results[i], truth["frames"][i]["points"])
        cells.append((f"#{i} {per_frame[i]:.1f}%", closeup))
    return contact_sheet([cells], cell_height=200)


def hue_stats(image: np.ndarray, lips: np.ndarray, skin: np.ndarray, cavity: np.ndarray | None):
    _, hue, _ = lux(image)
    out = {"lips": hue[lips], "skin": hue[skin & (hue < 255)]}
    if cavity is not None and cavity.any():
        out["cavity_saturated"] = (hue[cavity] >= 255).astype(float)
    return out


def polygon_mask(shape, polygon) -> np.ndarray:
    mask = np.zeros(shape[:2], np.uint8)
    cv2.fillPoly(mask, [np.round(np.asarray(polygon)).astype(np.int32)], 1)
    return mask > 0


def synthetic_hue(video: Path, truth) -> dict:
    """Lips between the outer and inner truth points (a coarse polygon), skin around the mouth."""
    stats = {"lips": [], "skin": [], "cavity_saturated": []}
    for f in open_footage(video):
        p = truth["frames"][f.index]["points"]
        outer = [p["corner_left"], p["outer_upper"], p["corner_right"], p["outer_lower"]]
        inner = [p["corner_left"], p["inner_upper"], p["corner_right"], p["inner_lower"]]
        o, i = polygon_mask(f.image.shape, outer), polygon_mask(f.image.shape, inner)
        w = p["corner_right"][0] - p["corner_left"][0]
        cx, cy = np.mean([v[0] for v in outer]), np.mean([v[1] for v in outer])
        ring = np.zeros(o.shape, bool)
        ring[int(cy - w) : int(cy + w), int(cx - w) : int(cx + w)] = True
        ring &= ~cv2.dilate(o.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
        s = hue_stats(f.image, o & ~i, ring, i if i.sum() > 10 else None)
        for k, v in s.items():
            stats[k].append(v)
    return {k: np.concatenate(v) if v else np.zeros(0) for k, v in stats.items()}


def photo_hue(dev: Path) -> dict:
    stats = {"lips": [], "skin": [], "cavity_saturated": []}
    for photo in sorted(dev.glob("300w_*.jpg")):
        image = cv2.imread(str(photo))
        pts = read_pts(photo.with_suffix(".pts"))
        o, i = polygon_mask(image.shape, pts[48:60]), polygon_mask(image.shape, pts[60:68])
        w = np.linalg.norm(pts[54] - pts[48])
        cx, cy = pts[48:60].mean(axis=0)
        ring = np.zeros(o.shape, bool)
        ring[int(cy - w) : int(cy + w), int(cx - w) : int(cx + w)] = True
        ring &= ~cv2.dilate(o.astype(np.uint8), np.ones((15, 15), np.uint8)).astype(bool)
        s = hue_stats(image, o & ~i, ring, i)
        for k, v in s.items():
            stats[k].append(v)
    return {k: np.concatenate(v) if v else np.zeros(0) for k, v in stats.items()}


def describe(stats: dict) -> str:
    lips, skin = stats["lips"], stats["skin"]
    cav = stats["cavity_saturated"]
    return (
        f"{np.mean(lips):.1f} ± {np.std(lips):.1f} | {np.mean(skin):.1f} ± {np.std(skin):.1f} | "
        f"{np.mean(skin) - np.mean(lips):.1f} | " + (f"{100 * cav.mean():.0f} %" if cav.size else "n/a")
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", default=str(ROOT / "out" / "synthetic"))
    ap.add_argument("--render", action="store_true", help="render every condition again")
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--dev", default=str(ROOT.parent / "shared" / "data" / "dev"))
    ap.add_argument("--out", default=str(ROOT / "out" / "bench"))
    args = ap.parse_args()
    clips, out, dev = Path(args.clips), Path(args.out), Path(args.dev)
    out.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Synthetic bench: the chain against exact ground truth",
        "",
        "Errors in % of the mouth width (occluded truth points not scored; the corners at the line's"
        " ends, where the rig's feature points are, not where annotators put a person's);"
        " FAP RMS in FAPU.",
        "",
        "| condition | lost | "
        + " | ".join(f"{n} mean / p95" for n in POINT_NAMES)
        + " | all mean | > 10 % | "
        + " | ".join(f"FAP {n}" for n in MAIN_FAPS)
        + " | target |",
        "|---" * (len(POINT_NAMES) + 5 + len(MAIN_FAPS)) + "|",
    ]
    pictures = []
    hue_rows = []
    for name in CONDITIONS:
        video, truth_path = clips / f"{name}.mp4", clips / f"{name}.truth.json"
        if args.render or not (video.exists() and truth_path.exists()):
            render(name, clips, args.samples)
        run, truth, errors, fap_rms, lost = evaluate(video, truth_path)
        mean, p95 = np.nanmean(errors, axis=0), np.nanpercentile(errors, 95, axis=0)
        beyond = float(np.mean(errors[np.isfinite(errors)] > 10.0))
        target = TARGETS.get(name)
        overall = float(np.nanmean(errors))
        verdict = "" if target is None else (f"≤ {target} % {'met' if overall <= target else 'NOT met'}")
        lines.append(
            f"| {name} | {lost} | "
            + " | ".join(f"{m:.1f} / {p:.1f}" for m, p in zip(mean, p95, strict=True))
            + f" | {overall:.2f} | {100 * beyond:.1f} % | "
            + " | ".join(f"{fap_rms[n]:.0f}" for n in MAIN_FAPS)
            + f" | {verdict} |"
        )
        sheet = worst_frames(video, run, truth, errors)
        cv2.imwrite(str(out / f"synthetic_worst_{name}.png"), sheet)
        pictures.append(f"![{name}](synthetic_worst_{name}.png)")
        if name in ("clean", "side_light", "dark_tone", "light_tone"):
            hue_rows.append((name, describe(synthetic_hue(video, truth))))
    lines += ["", "FAP targets on clean renders: RMS ≤ 60 FAPU on FAPs 3, 51, 52, 53, 54.", ""]
    lines += [
        "## LUX hue U: renders against real photos",
        "",
        "| source | lips U | skin U | skin - lips | cavity pixels at U = 255 |",
        "|---|---|---|---|---|",
    ]
    lines += [f"| render: {n} | {d} |" for n, d in hue_rows]
    if dev.is_dir() and list(dev.glob("300w_*.jpg")):
        lines.append(f"| dev photos (HELEN) | {describe(photo_hue(dev))} |")
    lines += ["", "## Worst frames (white crosses: truth)", ""] + pictures
    report = "\n".join(lines) + "\n"
    (out / "synthetic.md").write_text(report)
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())

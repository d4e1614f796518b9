"""Benchmark of the tracker on the whole development corpus: every photo and every clip.

    python scripts/benchmark_corpus.py [--dev ../shared/data/dev] [--out out/bench] [--jobs N]
                                       [--no-feedback] [--only photos|clips] [--compare OLD.json]
                                       [--mirrored] [--turned DEG] [--reduced F]

Photos: each folder of annotated photos (``photos/`` and the top level) tracked in one run as
``liptrack track DIR --stills`` does (the tracker's own face detection, nothing carried from one
photo to the next), scored against the photo's 68-point annotation. Clips: every dev clip tracked
as ``liptrack track CLIP`` does (feedback loop on unless ``--no-feedback``), scored frame by frame
against the reference landmarker's track.

An item's error is the mean distance of the six control points to the reference, in percent of the
reference's mouth width: per photo, and per clip the median over the frames where the reference
has a face and the tracker has points (frames it lost are counted apart). The report gives the
distribution over items (median, 90th percentile, share under 5 % and 10 %, share of gross
failures beyond 25 %), the lost frames, a plot of the distributions, a contact sheet of the 12
worst photos and one of the worst frames of the 3 worst clips, the points drawn (the reference's
as white crosses). Writes out/bench/corpus.md and corpus.json (per item: with ``--compare`` an
earlier corpus.json gives a before/after table).

``--mirrored`` tracks the whole corpus again mirrored left to right (the points mirrored back
before they are scored) and reports its distribution beside the corpus's: the same faces, but a
chain that leans on the corpus's own particulars (a side the light comes from, a turn most heads
share, a fix fitted to one clip's fold) does worse there. Unseen material is neither.
``--turned DEG`` tracks it again turned by DEG degrees each way (the points turned back): heads
rolled further than the corpus's own, as unseen footage has them. ``--reduced F`` tracks it
again with every frame reduced to F of its size (the points scaled back up): a camera of lower
resolution, or the face further from it.
"""

from __future__ import annotations

import os

# One core per worker: set before numpy and OpenCV start their pools.
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from liptrack.analysis.tracker import FrameResult, TrackerParams  # noqa: E402
from liptrack.app.session import RunOptions, track_footage  # noqa: E402
from liptrack.bench.metrics import (  # noqa: E402
    CLOSED_OPENING,
    OPEN_OPENING,
    SHOWN_OPEN,
    compare_tracks,
    is_closed,
    mouth_state_misses,
    opening,
    point_errors,
    points_from_ibug68,
    read_pts,
    signed_offsets,
)
from liptrack.bench.views import turned  # noqa: E402
from liptrack.io.footage import Footage, open_footage  # noqa: E402
from liptrack.loop.feedback import FeedbackParams  # noqa: E402
from liptrack.names import POINT_NAMES  # noqa: E402
from liptrack.viz.overlay import contact_sheet, mouth_closeup  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: Beyond this error (% of the mouth width) an item is a gross failure: the points are not on
#: the mouth's features (a lip found on a nostril, a moustache, a collar).
GROSS = 25.0
WORST_PHOTOS = 12
WORST_CLIPS = 3
WORST_FRAMES = 4


def photo_folders(dev: Path) -> list[Path]:
    """Folders of annotated photos: ``photos/`` and the top level (its 300-W photos)."""
    return [d for d in (dev / "photos", dev) if d.is_dir() and any(d.glob("*.pts"))]


def dev_clips(dev: Path) -> list[tuple[Path, Path]]:
    """(clip, reference track) pairs: the top level's and ``clips/``'s."""
    pairs = []
    for folder in (dev, dev / "clips"):
        for clip in sorted(folder.glob("*")):
            ref = folder / "reference" / (clip.stem + ".dlib68.json")
            if clip.is_file() and clip.suffix.lower() in {".mp4", ".mpg", ".avi", ".mov"} and ref.exists():
                pairs.append((clip, ref))
    return pairs


class MirroredFootage(Footage):
    """A footage whose frames come mirrored left to right; ``widths`` holds each frame's width
    by its source (a folder's pictures differ), to mirror the points back."""

    def __iter__(self):
        self.widths = {}
        for frame in super().__iter__():
            if frame.image is not None:
                frame.image = cv2.flip(frame.image, 1)
                self.widths[frame.source] = frame.image.shape[1]
            yield frame

    def back(self, result: FrameResult) -> FrameResult:
        """A result found on a mirrored frame, in the frame itself."""
        return result.mirrored(self.widths[result.source])


class TurnedFootage(Footage):
    """A footage whose frames come turned by ``degrees`` (counter-clockwise as seen) about
    their middle, on a canvas grown to hold the whole frame (black beyond it: views.turned): a
    head rolled that far more than in the footage itself. ``back`` turns a result's points back."""

    def __init__(self, path, degrees: float):
        super().__init__(path)
        self.degrees = degrees

    def __iter__(self):
        self.matrices = {}
        for frame in super().__iter__():
            if frame.image is not None:
                frame.image, self.matrices[frame.source] = turned(frame.image, self.degrees)
            yield frame

    def back(self, result: FrameResult) -> FrameResult:
        """A result found on a turned frame, in the frame itself: its points and contours."""
        m = cv2.invertAffineTransform(self.matrices[result.source]) if result.tracked else None
        return _moved(result, lambda xy: np.asarray(xy, float) @ m[:, :2].T + m[:, 2])


def _moved(result: FrameResult, move) -> FrameResult:
    """``result`` with its points, contours and box mapped by ``move`` ((n, 2) pixels -> (n, 2)
    pixels; the box: the bounds of its mapped corners), a view's result back in the frame."""
    if not result.tracked:
        return result
    result.points = {n: tuple(move(p).tolist()) for n, p in result.points.items()}
    for name in ("outer", "inner"):
        if getattr(result, name) is not None:
            setattr(result, name, move(getattr(result, name)))
    if result.bbox is not None:
        x0, y0, x1, y1 = result.bbox
        corners = move([(x0, y0), (x1, y0), (x0, y1), (x1, y1)])
        result.bbox = (*corners.min(axis=0).tolist(), *corners.max(axis=0).tolist())
    return result


class ReducedFootage(Footage):
    """A footage whose frames come reduced to ``factor`` of their size (area resampling, as a
    camera's own scaler does): a camera of lower resolution, or the face further away. Its
    ``width`` and ``height`` are the reduced frames' (the loop's camera is set from them);
    ``back`` scales a result's points up to the frame itself."""

    def __init__(self, path, factor: float):
        super().__init__(path)
        self.factor = factor
        self._source = Footage(path)  # decoded at its own size, checked against it
        self.width, self.height = self._size(self.width, self.height)

    def _size(self, width: int, height: int) -> tuple[int, int]:
        return max(1, round(width * self.factor)), max(1, round(height * self.factor))

    def __iter__(self):
        self.scales = {}
        for frame in self._source:
            if frame.image is not None:
                h, w = frame.image.shape[:2]
                size = self._size(w, h)
                frame.image = cv2.resize(frame.image, size, interpolation=cv2.INTER_AREA)
                self.scales[frame.source] = (w / size[0], h / size[1])
            yield frame
        # What the decoding could not give, for the run's warnings as on the footage itself.
        self.damaged, self.short = self._source.damaged, self._source.short

    def back(self, result: FrameResult) -> FrameResult:
        """A result found on a reduced frame, in the frame itself: its points and contours."""
        scale = np.array(self.scales[result.source]) if result.tracked else None
        # Pixel centres: (x + 0.5) * scale - 0.5.
        return _moved(result, lambda xy: (np.asarray(xy, float) + 0.5) * scale - 0.5)


def viewed(source: str, view: str | None) -> Footage:
    """The footage of ``source`` as a view shows it: None as it is, "mirrored", "turned D"
    (D degrees, signed) or "reduced F" (to F of its size)."""
    if view is None:
        return open_footage(source)
    if view == "mirrored":
        return MirroredFootage(source)
    kind, value = view.split()
    if kind == "reduced":
        return ReducedFootage(source, float(value))
    return TurnedFootage(source, float(value))


def _photo_entry(result: FrameResult, truth: dict) -> dict:
    entry = {"status": result.status, "reason": result.reason}
    if result.tracked:
        errors = point_errors(result.points, truth)
        entry["error"] = float(np.mean([errors[n] for n in POINT_NAMES]))
        entry["per_point"] = {n: round(errors[n], 2) for n in POINT_NAMES}
        offsets = signed_offsets(result.points, truth)
        entry["offsets"] = {n: [round(v, 2) for v in offsets[n]] for n in POINT_NAMES}
        entry["closed"] = is_closed(truth)
        entry["opening"] = [round(opening(result.points, truth), 2), round(opening(truth, truth), 2)]
        entry["result"] = result.to_json()
    return entry


def run_photos(folder: str, view: str | None = None) -> dict[str, dict]:
    """Every annotated photo of ``folder`` tracked in one run, as ``liptrack track DIR --stills``
    (in a ``view``: see viewed)."""
    folder = Path(folder)
    footage = viewed(folder, view)
    run = track_footage(footage, RunOptions(animation=None, feedback=None, stills=True))
    out = {}
    for result in run.results:
        pts = folder / Path(result.source).with_suffix(".pts")
        if not pts.exists():
            continue
        truth = points_from_ibug68(read_pts(pts))
        if view:  # found on the mirrored or turned picture: in the picture itself
            result = footage.back(result)
        out[str(folder / result.source)] = _photo_entry(result, truth)
    return out


def run_clip(
    clip: str,
    ref: str,
    feedback: bool,
    view: str | None = None,
    both_ways: bool = False,
    one_way: bool = False,
) -> dict:
    """A clip tracked as ``liptrack track CLIP`` does (with ``--both-ways`` or ``--one-way``;
    in a ``view``: see viewed), scored against its reference track."""
    t0 = time.perf_counter()
    footage = viewed(clip, view)
    options = RunOptions(
        TrackerParams(mirrored_looks=not one_way),
        feedback=FeedbackParams() if feedback else None,
        both_ways=both_ways,
    )
    run = track_footage(footage, options)
    seconds = time.perf_counter() - t0
    document = run.document
    if view:  # found on the mirrored or turned frames: in the frames themselves
        document = {"frames": [footage.back(r).to_json() for r in run.results]}
    reference = json.loads(Path(ref).read_text())
    cmp = compare_tracks(document, reference)
    per_frame = cmp["errors"].mean(axis=1)  # NaN where the tracker lost the frame
    scored = per_frame[np.isfinite(per_frame)]
    # The worst frames' entries, for the contact sheet (the frames lost when fewer are scored).
    order = np.argsort(-np.nan_to_num(per_frame, nan=-1.0))
    worst = [int(cmp["frames"][i]) for i in order[:WORST_FRAMES] if np.isfinite(per_frame[i])]
    worst += [int(f) for f in cmp["lost"][: WORST_FRAMES - len(worst)]]
    by_frame = {f["frame"]: f for f in document["frames"]}
    return {
        "frames": len(document["frames"]),
        "reference_frames": len(cmp["frames"]),
        "lost": len(cmp["lost"]),
        "lost_reasons": sorted({f.get("reason") or "" for f in document["frames"] if f["status"] == "lost"}),
        "error": float(np.median(scored)) if scored.size else float("nan"),
        "p90": float(np.percentile(scored, 90)) if scored.size else float("nan"),
        "gross_frames": int((scored > GROSS).sum()),
        "per_point": dict(
            zip(POINT_NAMES, np.nanmedian(cmp["errors"], axis=0).round(2).tolist(), strict=True)
        )
        if scored.size
        else {},
        "per_frame": {
            int(f): (None if not np.isfinite(e) else round(float(e), 2))
            for f, e in zip(cmp["frames"], per_frame, strict=True)
        },
        # The tracked frames' signed offsets (6 points x along, across), closed and open mouths.
        "offsets": {
            state: cmp["offsets"][(cmp["closed"] == (state == "closed")) & np.isfinite(per_frame)]
            .reshape(-1, 2 * len(POINT_NAMES))
            .round(2)
            .tolist()
            for state in ("closed", "open")
        },
        # The tracked frames' inner openings, tracked and the reference's (mouth_state_misses).
        "openings": cmp["openings"][np.isfinite(per_frame)].round(2).tolist(),
        "seconds": round(seconds, 2),
        "worst": [by_frame[f] for f in sorted(worst)],
        "fps": footage.fps,
        "width": footage.width,
        "height": footage.height,
    }


def distribution(errors: list[float]) -> dict:
    """Median, 90th percentile, shares under 5 % and 10 % and beyond GROSS of item errors
    (an item without an error, all lost, counts as gross)."""
    e = np.array([np.inf if v is None or not np.isfinite(v) else v for v in errors], float)
    if e.size == 0:
        return {}
    finite = np.where(np.isfinite(e), e, 1e9)
    return {
        "items": int(e.size),
        "median": float(np.median(finite)),
        "p90": float(np.percentile(finite, 90)),
        "under5": float(np.mean(e < 5.0)),
        "under10": float(np.mean(e < 10.0)),
        "gross": float(np.mean(e > GROSS)),
    }


def _distributions(photos: dict, clip_items: dict) -> dict:
    """The distributions of the photos', the clips' and the clips' frames' errors."""
    dist = {}
    if photos:
        dist["photos"] = distribution([p.get("error") for p in photos.values()])
    if clip_items:
        dist["clips"] = distribution([c["error"] for c in clip_items.values()])
        # Every frame with a face in the reference, one item each (a lost frame is gross): a
        # change that mends a clip's bad stretch shows here before it moves a clip's median.
        dist["clip frames"] = distribution([e for c in clip_items.values() for e in c["per_frame"].values()])
    return dist


def _fmt(v: float) -> str:
    return "lost" if v >= 1e8 else f"{v:.1f}"


def _distribution_rows(name: str, d: dict) -> str:
    return (
        f"| {name} | {d['items']} | {_fmt(d['median'])} | {_fmt(d['p90'])} | {100 * d['under5']:.0f} % "
        f"| {100 * d['under10']:.0f} % | {100 * d['gross']:.0f} % |"
    )


def _frames_of(clip: Path, wanted: set[int]) -> dict[int, np.ndarray]:
    out = {}
    for frame in open_footage(clip):
        if frame.index in wanted:
            out[frame.index] = frame.image
        if len(out) == len(wanted):
            break
    return out


def worst_clip_sheet(clip: Path, ref: Path, item: dict) -> list[tuple[str, np.ndarray]]:
    """The worst frames of one clip (their track entries kept by run_clip), drawn on the
    footage with the reference's points as crosses."""
    reference = {f["frame"]: f for f in json.loads(ref.read_text())["frames"]}
    images = _frames_of(clip, {entry["frame"] for entry in item["worst"]})
    cells = []
    for entry in item["worst"]:
        f = entry["frame"]
        error = item["per_frame"][f]
        label = f"{clip.stem[:18]} #{f} " + (f"{error:.0f}%" if error is not None else "lost")
        cells.append(
            (
                label,
                mouth_closeup(
                    images[f], FrameResult.from_json(entry), reference[f].get("points"), height=200
                ),
            )
        )
    return cells


def plot_distributions(path: Path, photos: list[float], clips: list[float], frames: list[float]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.4), dpi=100)
    for name, values in (("photos", photos), ("clips (median per clip)", clips), ("clip frames", frames)):
        v = np.sort(np.array([60.0 if (e is None or not np.isfinite(e)) else min(e, 60.0) for e in values]))
        if v.size:
            ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", label=f"{name}, {v.size}")
    for x, style in ((5, ":"), (10, "--"), (GROSS, "-.")):
        ax.axvline(x, color="k", ls=style, lw=0.8)
    ax.set_xlim(0, 60)
    ax.set_xlabel("error, % of the mouth width (60: 60 or more, or lost)")
    ax.set_ylabel("share of items at most")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _offset_lines(photos: dict, clip_items: dict) -> list[str]:
    """The table of each point's median signed offset (metrics.signed_offsets), closed and open
    mouths, photos and clip frames pooled: where the chain is off the same way on most faces."""
    groups = {}
    for state in ("closed", "open"):
        rows = [
            [c for n in POINT_NAMES for c in p["offsets"][n]]
            for p in photos.values()
            if "offsets" in p and p["closed"] == (state == "closed")
        ]
        groups[f"photos, {state}"] = np.array(rows, float).reshape(-1, 2 * len(POINT_NAMES))
        frames = [row for c in clip_items.values() for row in c["offsets"][state]]
        groups[f"clip frames, {state}"] = np.array(frames, float).reshape(-1, 2 * len(POINT_NAMES))
    groups = {k: v for k, v in groups.items() if len(v)}
    if not groups:
        return []
    lines = [
        "",
        "## Systematic offsets",
        "",
        "Each point's median signed offset from the reference, in % of the mouth width: along the "
        "mouth (a corner + outward, the mouth found wider; a middle point + toward the right corner) "
        f"and across it (+ down). Closed: the reference's inner lips within "
        f"{100 * CLOSED_OPENING:.0f} % of its width. A sign shared by both references is the chain's "
        "own bias, not one face's miss.",
        "",
        "| point | " + " | ".join(f"{k} ({len(v)}): along, across" for k, v in groups.items()) + " |",
        "|---" * (1 + len(groups)) + "|",
    ]
    for i, name in enumerate(POINT_NAMES):
        cells = [f"{np.median(v[:, 2 * i]):+.1f}, {np.median(v[:, 2 * i + 1]):+.1f}" for v in groups.values()]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def _state_lines(photos: dict, clip_items: dict) -> list[str]:
    """The table of mouths shown in the wrong state (metrics.mouth_state_misses): a closed
    mouth the animation opens, an open one it shuts. A corner a few pixels off moves the error
    as much and shows far less."""
    groups = {"photos": [p["opening"] for p in photos.values() if "opening" in p]}
    groups["clip frames"] = [o for c in clip_items.values() for o in c.get("openings", [])]
    rows = []
    for name, openings in groups.items():
        if openings:
            m = mouth_state_misses(np.array(openings, float))
            rows.append(
                f"| {name} | {m['closed']} | {100 * m['shown_open']:.0f} % | {m['open']} "
                f"| {100 * m['shown_closed']:.0f} % |"
            )
    if not rows:
        return []
    worst = sorted(
        (
            (Path(k).stem, mouth_state_misses(np.array(c.get("openings", []), float)))
            for k, c in clip_items.items()
        ),
        key=lambda kv: -kv[1]["shown_open"],
    )
    worst = [
        f"{name} {100 * m['shown_open']:.0f} % of {m['closed']}"
        for name, m in worst[:4]
        if m["shown_open"] > 0
    ]
    return [
        "",
        "## Mouths shown in the wrong state",
        "",
        f"Closed: the reference's inner lips within {100 * CLOSED_OPENING:.0f} % of its mouth width; shown "
        f"open: tracked more than {SHOWN_OPEN:.0f} % wider apart than the reference's (the animated lips "
        f"part where the speaker's are shut). Open: {OPEN_OPENING:.0f} % or more; shown closed: tracked "
        f"within {100 * CLOSED_OPENING:.0f} % (a spoken vowel missing).",
        "",
        "| items | closed | shown open | open | shown closed |",
        "|---|---|---|---|---|",
        *rows,
        *(["", "Clips whose closed frames are shown open most: " + ", ".join(worst) + "."] if worst else []),
    ]


def _view_lines(views: list[str], summary: dict, view_clips: dict, clip_items: dict) -> list[str]:
    """The distribution table of the corpus in ``views`` and each view's lost frames and clips
    beyond a 10 % median (against the corpus as it is)."""
    lines = ["", "| items | count | median | 90th percentile | under 5 % | under 10 % | gross |"]
    lines.append("|---|---|---|---|---|---|---|")
    for view in views:
        for kind, d in summary[view]["distribution"].items():
            lines.append(_distribution_rows(f"{kind}, {view}", d))
    lines.append("")
    for view in views:
        beyond = [
            f"{Path(k).stem} {c['error']:.1f} against {clip_items[k]['error']:.1f}"
            for k, c in sorted(view_clips[view].items(), key=lambda kv: -kv[1]["error"])
            if c["error"] > 10
        ]
        named = f" ({', '.join(beyond)})" if beyond else ""
        lines.append(
            f"Clips {view}: {summary[view]['lost_frames']} frames lost, "
            f"{len(beyond)} clips beyond a 10 % median{named}."
        )
    return lines


def _distribution_changes(old: dict, new: dict, prefix: str = "") -> list[str]:
    """The before/after table's rows of two runs' distributions (``prefix``: "mirrored ")."""
    lines = []
    for kind in ("photos", "clips", "clip frames"):
        a, b = old.get("distribution", {}).get(kind), new["distribution"].get(kind)
        if not a or not b:
            continue
        for key, label, pct in (
            ("median", "median", False),
            ("p90", "90th percentile", False),
            ("under5", "under 5 %", True),
            ("under10", "under 10 %", True),
            ("gross", f"beyond {GROSS:.0f} %", True),
        ):
            f = (lambda v: f"{100 * v:.0f} %") if pct else (lambda v: _fmt(v))
            lines.append(f"| {prefix}{kind}: {label} | {f(a[key])} | {f(b[key])} |")
    lines.append(f"| {prefix}clips: lost frames | {old.get('lost_frames', '?')} | {new['lost_frames']} |")
    return lines


def _compare_lines(old: dict, new: dict) -> list[str]:
    lines = ["", "## Before / after", "", "| measure | before | after |", "|---|---|---|"]
    lines += _distribution_changes(old, new)
    for view in new:  # the other views are the nearest to unseen faces: judged too
        if (view == "mirrored" or view.startswith(("turned ", "reduced "))) and old.get(view):
            lines += _distribution_changes(old[view], new[view], f"{view}: ")
    changed = []
    for kind in ("photos", "clips"):
        for name, item in new.get(kind, {}).items():
            before = old.get(kind, {}).get(name)
            if before is None:
                continue
            a = before.get("error", float("nan"))
            b = item.get("error", float("nan"))
            a = float("nan") if a is None else a
            b = float("nan") if b is None else b
            if np.isfinite(a) != np.isfinite(b) or (np.isfinite(a) and abs(a - b) > 2.0):
                changed.append((Path(name).name, a, b))
    if changed:
        lines += [
            "",
            "Items whose error moved by more than 2 points:",
            "",
            "| item | before | after |",
            "|---|---|---|",
        ]
        for name, a, b in sorted(
            changed, key=lambda c: -(abs(c[2] - c[1]) if np.isfinite(c[1] - c[2]) else 1e9)
        ):
            lines.append(f"| {name} | {a:.1f} | {b:.1f} |")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dev", default=str(ROOT.parent / "shared" / "data" / "dev"))
    ap.add_argument("--out", default=str(ROOT / "out" / "bench"))
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    ap.add_argument("--no-feedback", action="store_true", help="the chain alone on the clips")
    ap.add_argument("--only", choices=("photos", "clips"))
    ap.add_argument("--compare", help="an earlier corpus.json: a before/after table")
    ap.add_argument("--no-sheets", action="store_true", help="skip the contact sheets (faster)")
    ap.add_argument("--mirrored", action="store_true", help="the corpus mirrored left to right too")
    ap.add_argument(
        "--turned", type=float, metavar="DEG", help="the corpus turned by DEG degrees, either way, too"
    )
    ap.add_argument(
        "--reduced",
        type=float,
        metavar="F",
        help="the corpus reduced to F of its size too (a camera of lower resolution)",
    )
    ap.add_argument(
        "--both-ways", action="store_true", help="the clips tracked as `liptrack track --both-ways`"
    )
    ap.add_argument("--one-way", action="store_true", help="the clips tracked as `liptrack track --one-way`")
    args = ap.parse_args()
    if args.reduced is not None and not 0 < args.reduced < 1:
        ap.error(f"--reduced {args.reduced:g}: F is a share of the frames' size, between 0 and 1")
    dev, out = Path(args.dev), Path(args.out)
    if not dev.is_dir():
        print(f"error: {dev}: no development data (the corpus benchmark needs it)", file=sys.stderr)
        return 1
    out.mkdir(parents=True, exist_ok=True)
    feedback = not args.no_feedback
    folders = photo_folders(dev) if args.only != "clips" else []
    clips = dev_clips(dev) if args.only != "photos" else []
    t0 = time.perf_counter()
    photos: dict[str, dict] = {}
    clip_items: dict[str, dict] = {}
    # The corpus again in other views (see viewed): mirrored, turned either way, reduced.
    turned = [f"turned {args.turned:+g}", f"turned {-args.turned:+g}"] if args.turned else []
    reduced = [f"reduced {args.reduced:g}"] if args.reduced else []
    views = (["mirrored"] if args.mirrored else []) + turned + reduced
    view_photos: dict[str, dict[str, dict]] = {v: {} for v in views}
    view_clips: dict[str, dict[str, dict]] = {v: {} for v in views}
    from tqdm import tqdm

    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        # Photos in chunks of one folder's pictures (each chunk one --stills run), clips one each.
        jobs = []
        looks = (args.both_ways, args.one_way)  # run_clip's last two
        for view in [None, *views]:
            for folder in folders:
                jobs.append((view, None, pool.submit(run_photos, str(folder), view)))
            for clip, ref in clips:
                jobs.append((view, clip, pool.submit(run_clip, str(clip), str(ref), feedback, view, *looks)))
        for view, clip, job in tqdm(jobs, desc="corpus", unit="item", file=sys.stderr):
            if clip is None:
                (photos if view is None else view_photos[view]).update(job.result())
            else:
                (clip_items if view is None else view_clips[view])[str(clip.relative_to(dev))] = job.result()
    seconds = time.perf_counter() - t0
    photo_errors = [p.get("error") for p in photos.values()]
    clip_errors = [c["error"] for c in clip_items.values()]
    frame_errors = [e for c in clip_items.values() for e in c["per_frame"].values()]
    dist = _distributions(photos, clip_items)
    lost_frames = sum(c["lost"] for c in clip_items.values())
    summary = {
        "feedback": feedback,
        "distribution": dist,
        "lost_frames": lost_frames,
        "photos": {
            Path(k).relative_to(dev).as_posix(): {kk: vv for kk, vv in v.items() if kk != "result"}
            for k, v in photos.items()
        },
        "clips": {k: {kk: vv for kk, vv in v.items() if kk != "worst"} for k, v in clip_items.items()},
    }
    lines = [
        "# Corpus benchmark",
        "",
        f"Every dev photo ({len(photos)}: `liptrack track DIR --stills`, its own face detection) and "
        f"every dev clip ({len(clip_items)}: `liptrack track CLIP`, feedback loop "
        f"{'on' if feedback else 'off'}) against its annotation or the reference landmarker's track. "
        "An item's error: the mean distance of the six control points, in % of the reference's mouth "
        "width (a photo's; a clip's median over the frames the tracker has points in; `clip frames`: "
        "every frame of every clip with a face in the reference, a lost one gross). "
        f"Gross: beyond {GROSS:.0f} %. {seconds:.0f} s with {args.jobs} workers.",
        "",
        "| items | count | median | 90th percentile | under 5 % | under 10 % | gross |",
        "|---|---|---|---|---|---|---|",
    ]
    for kind, d in dist.items():
        lines.append(_distribution_rows(kind, d))
    if clip_items:
        ref_frames = sum(c["reference_frames"] for c in clip_items.values())
        gross_frames = sum(c["gross_frames"] for c in clip_items.values())
        lines += [
            "",
            f"Clips: {lost_frames} of {ref_frames} frames with a face in the reference lost, "
            f"{gross_frames} tracked frames beyond {GROSS:.0f} %; "
            f"{sum(c['error'] > 10 for c in clip_items.values())} clips beyond a 10 % median.",
        ]
    for view in views:
        seen = _distributions(view_photos[view], view_clips[view])
        summary[view] = {
            "distribution": seen,
            "lost_frames": sum(c["lost"] for c in view_clips[view].values()),
            "photos": {
                Path(k).relative_to(dev).as_posix(): v.get("error") for k, v in view_photos[view].items()
            },
            "clips": {k: v["error"] for k, v in view_clips[view].items()},
        }
    if "mirrored" in views:
        lines += [
            "",
            "## The corpus mirrored",
            "",
            "The same photos and clips mirrored left to right (the points mirrored back before they "
            "are scored): a chain that leans on the corpus's own particulars (the side the light comes "
            "from, a turn most heads share, a fix fitted to one clip) does worse here.",
        ]
        lines += _view_lines(["mirrored"], summary, view_clips, clip_items)
    if args.turned:
        lines += [
            "",
            f"## The corpus turned by {args.turned:g} degrees either way",
            "",
            "The same photos and clips turned about their middle (counter-clockwise +, on a canvas "
            "that holds the whole frame, black beyond it; the points turned back before they are "
            "scored): heads rolled further than the corpus's own, as unseen footage has them.",
        ]
        lines += _view_lines(turned, summary, view_clips, clip_items)
    if args.reduced:
        lines += [
            "",
            f"## The corpus reduced to {args.reduced:g} of its size",
            "",
            "The same photos and clips with every frame reduced (area resampling; the points scaled "
            "back up before they are scored): a camera of lower resolution, or the face further from "
            "it. Errors stay in % of the mouth width, so a chain that holds its figures here does not "
            "lean on the corpus's sizes.",
        ]
        lines += _view_lines(reduced, summary, view_clips, clip_items)
    lines += _offset_lines(photos, clip_items)
    lines += _state_lines(photos, clip_items)
    if args.compare and Path(args.compare).exists():
        lines += _compare_lines(json.loads(Path(args.compare).read_text()), summary)
    if clip_items:
        lines += [
            "",
            "## Clips",
            "",
            "| clip | size | frames | median | 90th pct | lost | gross frames | "
            + " | ".join(POINT_NAMES)
            + " | seconds |",
            "|---" * (8 + len(POINT_NAMES)) + "|",
        ]
        for name, c in sorted(clip_items.items(), key=lambda kv: -np.nan_to_num(kv[1]["error"], nan=1e9)):
            per_point = " | ".join(f"{c['per_point'].get(n, float('nan')):.1f}" for n in POINT_NAMES)
            lines.append(
                f"| {Path(name).name} | {c['width']}x{c['height']} | {c['frames']} | {c['error']:.1f} "
                f"| {c['p90']:.1f} | {c['lost']} | {c['gross_frames']} | {per_point} | {c['seconds']:.1f} |"
            )
    if photos:
        ranked = sorted(photos.items(), key=lambda kv: -(kv[1].get("error") or 1e9))
        lost = [(k, v) for k, v in ranked if "error" not in v]
        lines += [
            "",
            f"## Photos: the {WORST_PHOTOS} worst",
            "",
            "| photo | error | " + " | ".join(POINT_NAMES) + " |",
            "|---" * (2 + len(POINT_NAMES)) + "|",
        ]
        for name, p in ranked[:WORST_PHOTOS]:
            if "error" in p:
                pp = " | ".join(f"{p['per_point'][n]:.1f}" for n in POINT_NAMES)
                lines.append(f"| {Path(name).name} | {p['error']:.1f} | {pp} |")
            else:
                lines.append(f"| {Path(name).name} | lost: {p['reason']} |" + " |" * len(POINT_NAMES))
        if lost:
            lines += ["", f"{len(lost)} photos lost: " + ", ".join(Path(k).name for k, _ in lost)]
    if not args.no_sheets:
        if photos:
            cells = []
            for name, p in ranked[:WORST_PHOTOS]:
                image = cv2.imread(name)
                truth = points_from_ibug68(read_pts(Path(name).with_suffix(".pts")))
                if "result" in p:
                    result = FrameResult.from_json(p["result"])
                else:
                    result = FrameResult(0, 0.0, "lost", p["reason"])
                label = f"{Path(name).stem[-14:]} " + (f"{p['error']:.0f}%" if "error" in p else "lost")
                cells.append((label, mouth_closeup(image, result, truth, height=200)))
            rows = [cells[i : i + 4] for i in range(0, len(cells), 4)]
            cv2.imwrite(str(out / "corpus_worst_photos.png"), contact_sheet(rows, cell_height=200))
            lines += ["", "![the worst photos](corpus_worst_photos.png)"]
        if clip_items:
            worst = sorted(clip_items.items(), key=lambda kv: -np.nan_to_num(kv[1]["error"], nan=1e9))
            rows = []
            pairs = {str(c.relative_to(dev)): (c, r) for c, r in clips}
            for name, item in worst[:WORST_CLIPS]:
                clip, ref = pairs[name]
                rows.append(worst_clip_sheet(clip, ref, item))
            cv2.imwrite(str(out / "corpus_worst_clips.png"), contact_sheet(rows, cell_height=200))
            lines += ["", f"![the worst frames of the {WORST_CLIPS} worst clips](corpus_worst_clips.png)"]
        plot_distributions(out / "corpus_distribution.png", photo_errors, clip_errors, frame_errors)
        lines += ["", "![distributions](corpus_distribution.png)"]
    report = "\n".join(lines) + "\n"
    (out / "corpus.md").write_text(report)
    (out / "corpus.json").write_text(json.dumps(summary, indent=1))
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The feedback loop on real footage: failures painted on every dev clip, loop off against on.

    python scripts/benchmark_feedback_real.py [--dev ../shared/data/dev] [--out out/bench]
                                              [--jobs 2] [--kinds highlight,beard] [--clips NAME,..]

Every dev clip (``clips/`` and the top-level ones) is tracked clean and with each kind of
liptrack.bench.injected failure painted where its reference track puts the lips (highlight,
beard, teeth and dark gap, skin over one lip, a hand crossing the mouth, a lighting
change, heavy JPEG). Each run is tracked once; the loop works on copies of the same
results, so off and on differ by the loop alone. Scored against the clean clip's
reference: the points beyond 10 % of the mouth width in the painted frames (a lost frame
counts its six points), per kind summed over the clips (targets: at least 40 % fewer in
all, at least 20 % fewer in each kind, none worse), and the clean clips' median error with
and without the loop (never worse by more than 0.2 % of the mouth width).

The report also says what the loop's moves did, per action and point (how many of the points it
moved were beyond 10 % before and after), on the clean clips and with failures painted, and how
many mouths are shown in the wrong state (closed ones tracked open, open ones closed) off and on.

Writes out/bench/feedback_real.md and .json, a bar plot, and a contact sheet of the worst
corrected frames (white crosses: the reference; magenta: corrected points, joined to a
ring where the tracker had them; orange diamonds: the model's points; grey: occluded).
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import copy  # noqa: E402
import heapq  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor, as_completed  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from liptrack.analysis.tracker import Tracker, compile_loops  # noqa: E402
from liptrack.atomic import atomic_path  # noqa: E402
from liptrack.bench.injected import KINDS, paint, window  # noqa: E402
from liptrack.bench.metrics import (  # noqa: E402
    CLOSED_OPENING,
    OPEN_OPENING,
    SHOWN_OPEN,
    mouth_state_misses,
    opening,
    point_errors,
)
from liptrack.io.footage import open_footage  # noqa: E402
from liptrack.loop.feedback import FeedbackLoop  # noqa: E402
from liptrack.names import POINT_NAMES  # noqa: E402
from liptrack.viz.overlay import contact_sheet, mouth_closeup, off_on_plot  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BAD = 10.0  # % of the mouth width
SHEET_CELLS = 12


def dev_clips(dev: Path) -> list[tuple[str, Path, Path]]:
    """(name, video, reference) of every dev clip with a reference track."""
    out = []
    for folder in (dev, dev / "clips"):
        for video in sorted(folder.glob("*")):
            reference = folder / "reference" / f"{video.stem}.dlib68.json"
            if video.suffix.lower() in {".mp4", ".mpg", ".avi", ".mov"} and reference.exists():
                out.append((video.name, video, reference))
    return out


def _errors(result, ref_frame) -> np.ndarray:
    """(6,) errors in % of the reference mouth width; a lost frame: inf (every point bad)."""
    if not result.tracked:
        return np.full(len(POINT_NAMES), np.inf)
    e = point_errors(result.points, ref_frame["points"])
    return np.array([e[n] for n in POINT_NAMES])


def _opening(result, ref_frame) -> tuple[float, float]:
    """The tracked and the reference's inner openings (metrics.opening; NaN tracked: lost)."""
    true = opening(ref_frame["points"], ref_frame["points"])
    return (opening(result.points, ref_frame["points"]) if result.tracked else np.nan), true


def _state_counts(openings: list) -> list[int]:
    """[closed, shown open, open, shown closed] of (tracked, true) openings (mouth_state_misses)."""
    m = mouth_state_misses(np.array(openings, float))
    return [
        m["closed"],
        round(m["shown_open"] * m["closed"]),
        m["open"],
        round(m["shown_closed"] * m["open"]),
    ]


def _cell(image, result, ref_frame) -> bytes:
    """The mouth with the result, the loop's model points and the reference, as PNG bytes."""
    changed = {c.point for c in result.feedback or () if c.action != "kept"}
    truth = {n: tuple(v) for n, v in ref_frame["points"].items()}
    pic = mouth_closeup(image, result, truth=truth, corrected=changed, height=180, model=True)
    return cv2.imencode(".png", pic)[1].tobytes()


#: What the loop did with a point that was bad (loop off): its check's action when it moved
#: the point, else the rule that kept it, by the words of PointCheck.reason, in the order
#: check() applies the rules.
MOVED = {"occluded": "occluded", "replaced": "replaced", "resegmented": "re-segmented"}
KEPT_BY = (
    ("the model is off the face", "model off the face"),
    ("not corrected:", "point not checked for this speaker"),
    ("further from the face's", "corner further from the face's"),
    ("confirms the tracker", "re-run confirms the tracker"),
    ("no nearer the model", "no nearer the model"),
    ("lower the inner upper lip", "inner upper lip lowered"),
    ("against the pixels", "against the pixels"),
    ("no neighbouring frame", "no neighbouring frame"),
    ("would jump", "would jump"),
    ("further from frame", "further from the neighbours' point"),
)
NOT_FLAGGED, NOT_CHECKED = "not flagged: within the limit", "not checked"
#: A point beyond its limit that the fit did not find bad (feedback.ModelFit.spared).
SPARED = (
    ("fitted to the rest is no mouth", "beyond the limit: the rest is no mouth"),
    ("spreads of the model", "beyond the limit: within the model's spread"),
    ("out already", "beyond the limit: max_bad points out already"),
    ("the other corner is out", "beyond the limit: the other corner out"),
    ("without it is no mouth", "beyond the limit: no mouth without it"),
    ("does not make the rest agree", "beyond the limit: leaving it out does not help"),
)
WHY = [
    NOT_CHECKED,
    *MOVED.values(),
    NOT_FLAGGED,
    *(label for _, label in SPARED),
    *(label for _, label in KEPT_BY),
    "other",
]


def _why(check) -> str:
    """The WHY category of one point's check (None: the frame was not checked)."""
    if check is None:
        return NOT_CHECKED
    if check.action != "kept":
        return MOVED.get(check.action, "other")
    verdict, _, rest = check.reason.partition(";")
    if "not bad:" in verdict:
        return next(label for words, label in SPARED if words in verdict)
    if "within" in verdict:
        return NOT_FLAGGED
    return next((label for words, label in KEPT_BY if words in rest), "other")


def run_kind(video: str, ref_frames: dict, frames: int, kind: str, clean: dict | None = None) -> dict:
    """One clip with one kind painted (or "clean"): bad points off and on in the painted
    frames (and in the same frames of the ``clean`` run's errors, loop off), what the loop
    did there, the worst corrected frames as pictures."""
    t0 = time.perf_counter()
    first, last = (0, frames) if kind == "clean" else window(kind, frames)
    footage = open_footage(video)
    tracker = Tracker(fps=footage.fps)
    loop = FeedbackLoop(footage.width, footage.height)
    e_off, e_on = {}, {}
    open_off, open_on = {}, {}  # frame -> (tracked, reference) inner openings
    worst: list = []  # a heap of (mean error on, frame, picture) of corrected frames
    counts = {"corrected": 0, "occluded": 0, "changed_points": 0, "worse_points": 0}
    why: dict[str, int] = {}  # what the loop did with the points bad off (WHY)
    #: Per "action point" the loop moved: [moved, bad before, bad after] (see _moves_table).
    moves: dict[str, list[int]] = {}

    def finished(image, result):
        f = ref_frames.get(result.frame)
        if f is None:
            return
        e = e_on[result.frame] = _errors(result, f)
        open_on[result.frame] = _opening(result, f)
        if not first <= result.frame < last:
            return
        counts["corrected"] += result.status == "corrected"
        counts["occluded"] += bool(result.occluded)
        if result.frame in e_off:
            checks = {c.point: c for c in result.feedback or ()}
            for name, error in zip(POINT_NAMES, e_off[result.frame], strict=True):
                if error > BAD:
                    label = _why(checks.get(name))
                    why[label] = why.get(label, 0) + 1
        changed = [c for c in result.feedback or () if c.action != "kept"]
        if not changed:
            return
        before = e_off[result.frame]
        for c in changed:
            i = POINT_NAMES.index(c.point)
            counts["changed_points"] += 1
            counts["worse_points"] += bool(e[i] > before[i] + 1.0)
            tally = moves.setdefault(_move(c, result), [0, 0, 0])
            tally[0] += 1
            tally[1] += bool(before[i] > BAD)
            tally[2] += bool(e[i] > BAD)
        score = float(np.mean(np.minimum(e, 100.0)))
        if len(worst) < 3 or score > worst[0][0]:
            item = (score, result.frame, _cell(image, result, f))
            (heapq.heappush if len(worst) < 3 else heapq.heapreplace)(worst, item)

    for frame in footage:
        f = ref_frames.get(frame.index)
        image = frame.image if kind == "clean" else paint(frame.image, f or {}, kind, frame.index, frames)
        result = tracker.track(image, frame.index, frame.time)
        if f is not None:
            e_off[frame.index] = _errors(result, f)
            open_off[frame.index] = _opening(result, f)
        for im, r in loop.push(image, copy.deepcopy(result)):
            finished(im, r)
    for im, r in loop.finish():
        finished(im, r)
    painted = [i for i in e_off if first <= i < last]
    off = np.array([e_off[i] for i in painted]).reshape(-1, 6)
    on = np.array([e_on[i] for i in painted]).reshape(-1, 6)
    mean_off = np.array([np.mean(e) if np.isfinite(e).all() else np.nan for e in off])
    mean_on = np.array([np.mean(e) if np.isfinite(e).all() else np.nan for e in on])
    base = np.array([clean[i] for i in painted]).reshape(-1, 6) if clean is not None else off
    return {
        "painted_frames": len(painted),
        "bad_clean": int((base > BAD).sum()),
        "bad_off": int((off > BAD).sum()),
        "bad_on": int((on > BAD).sum()),
        "median_off": float(np.nanmedian(mean_off)) if np.isfinite(mean_off).any() else None,
        "median_on": float(np.nanmedian(mean_on)) if np.isfinite(mean_on).any() else None,
        "lost": int((~np.isfinite(off)).all(axis=1).sum()),
        # Mouths shown in the wrong state in the painted frames (_state_counts), off and on.
        "states_off": _state_counts([open_off[i] for i in painted]),
        "states_on": _state_counts([open_on[i] for i in painted if i in open_on]),
        **counts,
        "why": why,
        "moves": moves,
        "notes": loop.describe().get("notes", []),
        "seconds": round(time.perf_counter() - t0, 2),
        "worst": [(score, frame, png) for score, frame, png in sorted(worst, reverse=True)],
        "errors_off": e_off if kind == "clean" else None,
    }


def run_clip(name: str, video: str, reference: str, kinds: list[str]) -> dict:
    """The clean clip and every kind painted on it."""
    ref = json.loads(Path(reference).read_text())
    ref_frames = {f["frame"]: f for f in ref["frames"] if f.get("points")}
    frames = len(ref["frames"])
    runs = {"clean": run_kind(video, ref_frames, frames, "clean")}
    clean = runs["clean"].pop("errors_off")
    for kind in kinds:
        runs[kind] = run_kind(video, ref_frames, frames, kind, clean)
        runs[kind].pop("errors_off")
    return {"clip": name, "frames": frames, "kinds": runs}


def report(results: list[dict], kinds: list[str], out: Path, sheets: bool) -> str:
    lines = [
        "# The feedback loop on real footage: failures painted on the dev clips",
        "",
        f"{len(results)} clips. Points beyond {BAD:.0f} % of the mouth width in the painted frames, "
        "against the clean clip's reference track (a lost frame counts its six points); loop off "
        "against on, the same tracked frames.",
        "",
        "| failure | painted frames | > 10 % clean | > 10 % off | > 10 % on | fewer | of those the failure "
        "added | clips worse | frames corrected | frames occluded | points moved | moved and worse |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    bars, total, summary = [], [0, 0], {}
    for kind in kinds:
        rows = [r["kinds"][kind] for r in results]
        off, on = sum(r["bad_off"] for r in rows), sum(r["bad_on"] for r in rows)
        clean = sum(r["bad_clean"] for r in rows)
        added = 100.0 * (off - on) / (off - clean) if off > clean else 0.0
        worse = [res["clip"] for res, r in zip(results, rows, strict=True) if r["bad_on"] > r["bad_off"]]
        fewer = 100.0 * (1 - on / off) if off else 0.0
        total[0] += off
        total[1] += on
        summary[kind] = {
            "bad_clean": clean,
            "bad_off": off,
            "bad_on": on,
            "fewer_percent": round(fewer, 1),
            "clips_worse": worse,
        }
        lines.append(
            f"| {kind} | {sum(r['painted_frames'] for r in rows)} | {clean} | {off} | {on} | {fewer:.0f} % | "
            f"{added:.0f} % | "
            f"{len(worse)} | {sum(r['corrected'] for r in rows)} | {sum(r['occluded'] for r in rows)} | "
            f"{sum(r['changed_points'] for r in rows)} | {sum(r['worse_points'] for r in rows)} |"
        )
        bars.append((kind, off, on))
    fewer = 100.0 * (1 - total[1] / total[0]) if total[0] else 0.0
    each = all(s["fewer_percent"] >= 20 and s["bad_on"] <= s["bad_off"] for s in summary.values())
    lines += [
        "",
        f"All failures: {total[0]} -> {total[1]} points beyond {BAD:.0f} %, {fewer:.0f} % fewer "
        f"(target >= 40 %: {'met' if fewer >= 40 else 'NOT met'}); each kind >= 20 % fewer and none "
        f"worse: {'met' if each else 'NOT met'}.",
        "",
        "'> 10 % clean': the same frames unpainted, loop off (the tracker's own misses); 'of those the "
        "failure added': the share of the points that the painting made bad (off - clean) that the loop "
        "removed. Counts of what the loop did are over the painted frames. "
        "'points moved': control points the loop changed (re-segmented, replaced or held as occluded); "
        "'moved and worse': those that ended more than 1 % of the mouth width further from the reference.",
        "",
        "![points beyond 10 %](feedback_real.png)",
        "",
    ]
    lines += _why_table(results, kinds)
    lines += _moves_table(results, kinds)
    lines += _states_table(results, kinds)
    lines += [
        "## Clean clips: the loop never worse",
        "",
        "| clip | median off | median on | change | > 10 % off | > 10 % on | frames corrected | "
        "points moved | moved and worse | notes |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    changes = []
    for res in results:
        c = res["kinds"]["clean"]
        if c["median_off"] is None or c["median_on"] is None:
            change = float("nan")
        else:
            change = c["median_on"] - c["median_off"]
        changes.append(change)
        lines.append(
            f"| {res['clip']} | {c['median_off']:.2f} | {c['median_on']:.2f} | {change:+.2f} | "
            f"{c['bad_off']} | {c['bad_on']} | {c['corrected']} | {c['changed_points']} | "
            f"{c['worse_points']} | {'; '.join(c['notes']) or '-'} |"
        )
    changes = np.array(changes)
    worst_change = float(np.nanmax(changes)) if np.isfinite(changes).any() else 0.0
    lines += [
        "",
        f"Worst change of a clip's median: {worst_change:+.2f} % of the mouth width "
        f"(target: never worse by more than 0.2: {'met' if worst_change <= 0.2 else 'NOT met'}); "
        f"median change {float(np.nanmedian(changes)):+.2f}.",
        "",
    ]
    off_on_plot(bars, out / "feedback_real.png", f"points beyond {BAD:.0f} % of the mouth width", (8, 3.2))
    if sheets:
        cells = []
        for res in results:
            for kind in kinds:
                for score, frame, png in res["kinds"][kind]["worst"]:
                    cells.append((score, f"{res['clip'][:18]} {kind} {frame}: {score:.0f} %", png))
        cells = sorted(cells, key=lambda c: c[0], reverse=True)[:SHEET_CELLS]
        if cells:
            pics = [
                (label, cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR))
                for _, label, png in cells
            ]
            sheet = contact_sheet([pics[i : i + 4] for i in range(0, len(pics), 4)], cell_height=180)
            with atomic_path(out / "feedback_real_worst.png") as tmp:
                cv2.imwrite(tmp, sheet)
            lines += [
                "## The worst corrected frames",
                "",
                "White crosses: the reference; magenta: the points the loop changed, joined to a ring "
                "where the tracker had them; orange diamonds: the model's points; grey: occluded points.",
                "",
                "![worst corrected frames](feedback_real_worst.png)",
                "",
            ]
    doc = {
        "kinds": summary,
        "total": {"bad_off": total[0], "bad_on": total[1], "fewer_percent": round(fewer, 1)},
        "clean_change": dict(
            zip([r["clip"] for r in results], [round(float(c), 3) for c in changes], strict=True)
        ),
        "clips": [
            {
                "clip": r["clip"],
                "kinds": {k: {a: b for a, b in v.items() if a != "worst"} for k, v in r["kinds"].items()},
            }
            for r in results
        ],
    }
    with atomic_path(out / "feedback_real.json") as tmp:
        Path(tmp).write_text(json.dumps(doc, indent=1))
    return "\n".join(lines) + "\n"


def _why_table(results: list[dict], kinds: list[str]) -> list[str]:
    """What the loop did with the points that were bad with it off, per kind, as shares."""
    tallies = {k: {} for k in kinds}
    for res in results:
        for kind in kinds:
            for label, n in res["kinds"][kind]["why"].items():
                tallies[kind][label] = tallies[kind].get(label, 0) + n
    shown = [lb for lb in WHY if any(t.get(lb) for t in tallies.values())]
    lines = [
        "## Why the loop left the bad points",
        "",
        f"Each point beyond {BAD:.0f} % with the loop off, in the painted frames, by what the loop did "
        "with it (its check's action, or the rule that kept it: PointCheck.reason), % of those points.",
        "",
        "| failure | bad points off | " + " | ".join(shown) + " |",
        "|---|---|" + "---|" * len(shown),
    ]
    for kind, tally in tallies.items():
        total = sum(tally.values())
        shares = [f"{100.0 * tally.get(lb, 0) / total:.1f}" if total else "-" for lb in shown]
        lines.append(f"| {kind} | {total} | " + " | ".join(shares) + " |")
    return lines + [""]


def _states_table(results: list[dict], kinds: list[str]) -> list[str]:
    """Mouths shown in the wrong state, loop off -> on, per kind and on the clean clips: what
    an animator sees of the loop (a closed mouth opened, a vowel lost), which the point counts
    weigh no more than a corner a few pixels off."""
    lines = [
        "## Mouths shown in the wrong state",
        "",
        "In the painted frames (every frame of the clean clips), against the clean clip's reference: "
        f"closed mouths (its inner lips within {100 * CLOSED_OPENING:.0f} % of its mouth width) tracked "
        f"more than {SHOWN_OPEN:.0f} % more open, and open ones ({OPEN_OPENING:.0f} % or more) tracked "
        f"within {100 * CLOSED_OPENING:.0f} % (metrics.mouth_state_misses); a lost frame is neither. "
        "Loop off -> on.",
        "",
        "| failure | closed frames | shown open | open frames | shown closed |",
        "|---|---|---|---|---|",
    ]
    for kind in ("clean", *kinds):
        off = np.sum([r["kinds"][kind]["states_off"] for r in results], axis=0)
        on = np.sum([r["kinds"][kind]["states_on"] for r in results], axis=0)
        lines.append(f"| {kind} | {off[0]} | {off[1]} -> {on[1]} | {off[2]} | {off[3]} -> {on[3]} |")
    return [*lines, ""]


def _move(check, result) -> str:
    """A changed point's kind of move: its action and point, and for a mid-lip point which way
    it went (the model's contours can err one way: see TUNING.md)."""
    move = f"{check.action} {check.point}"
    if check.point.startswith("corner") or check.tracked is None:
        return move
    return f"{move} {'down' if result.points[check.point][1] > check.tracked[1] else 'up'}"


def _moves_table(results: list[dict], kinds: list[str]) -> list[str]:
    """What the loop's moves did, per action, point and way, on the clean clips and summed over
    the painted kinds: a kind of move that makes more right points bad than bad points right is
    one the loop should not make."""
    tallies: dict[str, dict[str, np.ndarray]] = {"clean": {}, "painted": {}}
    for res in results:
        for kind in ("clean", *kinds):
            side = tallies["clean" if kind == "clean" else "painted"]
            for move, t in res["kinds"][kind]["moves"].items():
                side[move] = side.get(move, np.zeros(3, int)) + t
    lines = [
        "## What the loop's moves did",
        "",
        f"The points the loop moved, by action and point (a mid-lip point's way, up or down, in "
        f"the frame): how many, and how many of them were "
        f"beyond {BAD:.0f} % of the mouth width before the move and after it.",
        "",
        "| move | clean: moved | beyond before -> after | painted: moved | beyond before -> after |",
        "|---|---|---|---|---|",
    ]
    for move in sorted(set(tallies["clean"]) | set(tallies["painted"])):
        cells = []
        for side in ("clean", "painted"):
            n, before, after = tallies[side].get(move, np.zeros(3, int)).tolist()
            cells.append(f"{n} | {before} -> {after}" if n else "- | -")
        lines.append(f"| {move} | " + " | ".join(cells) + " |")
    return lines + [""]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dev", default=str(ROOT.parent / "shared" / "data" / "dev"))
    ap.add_argument("--out", default=str(ROOT / "out" / "bench"))
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--kinds", default=",".join(KINDS), help="comma-separated failure kinds")
    ap.add_argument("--clips", default=None, help="comma-separated clip names (default: all)")
    ap.add_argument("--no-sheets", action="store_true")
    args = ap.parse_args()
    dev, out = Path(args.dev), Path(args.out)
    kinds = [k for k in args.kinds.split(",") if k]
    unknown = [k for k in kinds if k not in KINDS]
    if unknown:
        ap.error(f"unknown failure kinds: {', '.join(unknown)} (known: {', '.join(KINDS)})")
    clips = dev_clips(dev)
    if args.clips:
        wanted = set(args.clips.split(","))
        clips = [c for c in clips if c[0] in wanted or Path(c[0]).stem in wanted]
    if not clips:
        print(f"no dev clips with reference tracks under {dev}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    from tqdm import tqdm

    results = []
    # Each worker runs the chain's loops compiled, as a track does (the same numbers).
    with ProcessPoolExecutor(max_workers=max(1, args.jobs), initializer=compile_loops) as pool:
        futures = [pool.submit(run_clip, name, str(v), str(r), kinds) for name, v, r in clips]
        for future in tqdm(as_completed(futures), total=len(futures), desc="clips", file=sys.stderr):
            results.append(future.result())
    results.sort(key=lambda r: r["clip"])
    text = report(results, kinds, out, not args.no_sheets)
    with atomic_path(out / "feedback_real.md") as tmp:
        Path(tmp).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

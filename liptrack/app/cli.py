"""Command line: lip tracking, FAPs and the animated rig from footage of a speaking face.

Every error a user can cause is one line on stderr and a non-zero exit status,
never a traceback; outputs are written atomically, so none is left half-written.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from ..analysis.face import clip_box
from ..analysis.tracker import TrackerParams
from ..atomic import check_outputs, check_writable
from ..errors import LiptrackError
from ..io.fapfile import fap_stream, fap_text, write_fap
from ..io.footage import open_footage, sample_clip
from ..io.trackfile import dumps, read_track, write_track
from ..loop.feedback import FeedbackParams
from ..model.dynamics import DAMPING, TIME_CONSTANT, DynamicsParams
from ..model.faps import AnimationParams, recalibrate
from ..model.retarget import load_mapping, mapping_source, parse_gains
from ..names import TRACKED
from . import interrupts
from .live import LIVE_PORT
from .session import Cancelled, CancelledEarly, RunOptions, TrackOutputs, track_footage

EXIT_USAGE, EXIT_INPUT, EXIT_CANCELLED = 2, 1, 130


class UsageError(LiptrackError):
    pass


def _face_box(text: str, path: Path, width: int, height: int) -> tuple[int, int, int, int]:
    """The --face box, clipped to the frames (a face at the frame's edge, or another detector's
    box, may reach outside them: a warning says so)."""
    try:
        values = [float(v) for v in text.split(",")]
        if len(values) != 4 or not all(math.isfinite(v) for v in values):
            raise ValueError
        x, y, w, h = (int(round(v)) for v in values)
    except ValueError:
        raise UsageError(f"--face {text!r}: expected X,Y,W,H in pixels, e.g. 80,60,160,160") from None
    if w <= 0 or h <= 0:
        raise UsageError(f"--face {text}: the box is empty (its width and height must be above 0)")
    clipped = clip_box((x, y, w, h), (height, width))
    if clipped is None:
        raise UsageError(
            f"--face {text}: the box lies outside the {width}x{height} frames of {path} "
            f"(it must overlap x 0-{width}, y 0-{height})"
        )
    if clipped != (x, y, w, h):
        cx, cy, cw, ch = clipped
        print(
            f"liptrack: warning: --face {text} reaches outside the {width}x{height} frames of {path}; "
            f"clipped to {cx},{cy},{cw},{ch}",
            file=sys.stderr,
        )
    return clipped


def _frame_range(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    try:
        first, last = (int(v) for v in text.split(":"))
    except ValueError:
        raise UsageError(f"{text!r}: expected FIRST:LAST frame numbers, e.g. 0:9") from None
    if first < 0 or last < first:
        raise UsageError(f"{text}: the range must run forward from frame 0 or later")
    return (first, last)


MAX_FPS = 1000.0


def _fps(fps: float | None) -> float | None:
    """--fps: a frame rate, finite and above 0 (at most MAX_FPS), or None."""
    if fps is not None and not (math.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise UsageError(f"--fps {fps}: a frame rate must be above 0 and at most {MAX_FPS:g}")
    return fps


def _animation(args) -> AnimationParams:
    if not (math.isfinite(args.time_constant) and args.time_constant >= 0) or not 0 < args.damping <= 5:
        raise UsageError("--time-constant must be >= 0 seconds and --damping in (0, 5]")
    mapping = load_mapping(args.mapping)
    gains = parse_gains(args.gain)
    if gains:
        mapping = mapping.with_gain(gains)
    return AnimationParams(
        frame_range=_frame_range(args.calibration),
        mirrored=args.mirrored,
        dynamics=DynamicsParams(time_constant=args.time_constant, damping=args.damping),
        mapping=mapping,
    )


def _feedback(args) -> FeedbackParams:
    if args.feedback_threshold is not None and not 0 < args.feedback_threshold <= 5:
        raise UsageError("--feedback-threshold must be in (0, 5] MNS (0.25 is about 10 % of the mouth width)")
    threshold = args.feedback_threshold if args.feedback_threshold is not None else FeedbackParams().threshold
    return FeedbackParams(enabled=not args.no_feedback, threshold=threshold)


def _options(args, face: tuple[int, int, int, int] | None = None, stills: bool = False) -> RunOptions:
    """The run's options from the command line (one object for track, bake and batches)."""
    smoothing = not getattr(args, "no_smoothing", False)
    both_ways, one_way = getattr(args, "both_ways", False), getattr(args, "one_way", False)
    if both_ways and one_way:
        raise UsageError("--both-ways and --one-way contradict each other: give one")
    tracker = TrackerParams(face=face, mirrored_looks=not one_way)
    return RunOptions(tracker, _animation(args), _feedback(args), stills, smoothing, both_ways)


def _summary(run, out: Path | None) -> str:
    frames = run.document["frames"]
    tracked = sum(f["status"] in TRACKED for f in frames)
    corrected = sum(f["status"] == "corrected" for f in frames)
    where = f" -> {out}" if out else ""
    note = " (cancelled: partial results kept)" if run.cancelled else ""
    occluded = sum(bool(f.get("occluded")) for f in frames)
    loop = ""
    if run.document.get("feedback", {}).get("enabled"):
        loop = f", {corrected} corrected by the feedback loop"
        loop += f" ({occluded} with lips hidden, held)" if occluded else ""
    return f"{run.document['source']}: {tracked}/{len(frames)} frames tracked{loop}{where}{note}"


def _batch_mode(args) -> bool:
    """Several inputs, or --out-dir: a batch (see batch.py)."""
    if args.out_dir is None and len(args.input) > 1:
        raise UsageError(f"{len(args.input)} inputs: give --out-dir DIR for their outputs (one set per take)")
    for name in ("jobs", "force", "cluster"):
        if args.out_dir is None and getattr(args, name) not in (None, False):
            raise UsageError(f"--{name} is for batches: give --out-dir DIR")
    if args.jobs is not None and args.jobs < 1:
        raise UsageError("--jobs must be at least 1")
    return args.out_dir is not None


def _suffix(text: str, option: str, kinds=None) -> str:
    """A batch's output suffix (.usdc): each take's file is TAKE + it."""
    if not text.startswith(".") or "/" in text or os.sep in text or len(text) < 2:
        raise UsageError(
            f"{option} {text}: with --out-dir, give each take's suffix (such as .usdc), not a file"
        )
    if kinds is not None and text.lower() not in kinds:
        raise UsageError(f"{option} {text}: unknown output type (use one of {', '.join(sorted(kinds))})")
    return text


#: What a batch offers instead of an option that names one take's file.
_BATCH_INSTEAD = {
    "-o": "--out-dir (each take's TAKE.track.json)",
    "--face": "one command per take (faces differ between takes)",
    "*": "liptrack bake --out-dir DIR --out .json --out .fap --overlay .mp4",
}


def _run_batch(args, command: str, suffixes: list[str], options: dict, refused: dict) -> int:
    """Run a batch of takes and print its summary table (exit 1 when a take failed)."""
    from .batch import TakeJob, find_takes, run_batch, summary_table, take_outputs

    for option, value in refused.items():
        if value:
            instead = _BATCH_INSTEAD.get(option, _BATCH_INSTEAD["*"])
            raise UsageError(f"{option} names one take's file; in a batch use {instead}")
    out_dir = Path(args.out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"--out-dir {out_dir}: is a file, not a folder")
    # An overlay or preview per take: TAKE.overlay.mp4, TAKE.preview.png.
    pictures = {
        key: f".{key}{_suffix(suffix, '--' + key)}"
        for key in ("overlay", "preview")
        if (suffix := getattr(args, key, None))
    }
    fps = _fps(args.fps)
    jobs = []
    for take in find_takes(args.input):
        take_options = {**options, **{key: out_dir / f"{take.name}{s}" for key, s in pictures.items()}}
        outputs = take_outputs(take, out_dir, [*suffixes, *pictures.values()])
        jobs.append(TakeJob(take, command, outputs, take_options, fps=fps))
    extra = [getattr(args, "rig", None), mapping_source(options["options"].animation.mapping)]
    run = run_batch(
        jobs,
        out_dir,
        n_jobs=args.jobs,
        cluster=args.cluster,
        force=args.force,
        extra_inputs=extra,
        progress=not args.quiet,
    )
    print(summary_table(run.results))
    print(f"summary: {', '.join(str(p) for p in run.summary)}", file=sys.stderr)
    if run.cancelled:
        print(
            "liptrack: cancelled; the finished takes are complete, the stopped ones left nothing",
            file=sys.stderr,
        )
        return EXIT_CANCELLED
    return EXIT_INPUT if run.failed else 0


def cmd_track(args) -> int:
    if _batch_mode(args):
        options = {"options": _options(args, stills=args.stills)}
        refused = {
            "-o": args.output,
            "--face": args.face,
            "--overlay": args.overlay,
            "--debug": args.debug,
            "--fap": args.fap,
        }
        return _run_batch(args, "track", [".track.json"], options, refused)
    args.input = args.input[0]
    footage = open_footage(args.input, fps=_fps(args.fps))
    face = _face_box(args.face, footage.path, footage.width, footage.height) if args.face else None
    _one_stdout(("-o", args.output), ("--fap", args.fap))
    to_stdout = args.output == "-"  # the track on standard output, for a pipe
    fap_stdout = args.fap == "-"
    out = None if to_stdout else Path(args.output) if args.output else Path(footage.path.stem + ".track.json")
    outputs = TrackOutputs(
        json=out,
        overlay=Path(args.overlay) if args.overlay else None,
        debug=Path(args.debug) if args.debug else None,
        sheet=Path(args.debug) / "stages.png" if args.debug else None,
        fap=Path(args.fap) if args.fap and not fap_stdout else None,
    )
    run = track_footage(footage, _options(args, face, stills=args.stills), outputs, progress=not args.quiet)
    if to_stdout:
        sys.stdout.buffer.write(dumps(run.document) + b"\n")
        sys.stdout.flush()
    if fap_stdout and "calibration" in run.document:
        sys.stdout.write(fap_text(fap_stream(run.document, footage.path.stem)))
        sys.stdout.flush()
    print(_summary(run, out), file=sys.stderr)
    if args.fap and "calibration" not in run.document and not run.cancelled:
        where = "standard output" if args.fap == "-" else args.fap
        print(f"liptrack: {where} not written: {run.warning or 'no FAPs'}", file=sys.stderr)
        return EXIT_INPUT
    if args.overlay and not Path(args.overlay).exists() and not run.cancelled:
        print(f"liptrack: {run.warning or args.overlay + ': not written'}", file=sys.stderr)
        return EXIT_INPUT
    if run.warning:
        print(f"liptrack: warning: {run.warning}", file=sys.stderr)
    return 0


def _one_stdout(*outputs: tuple[str, str | None]) -> None:
    """At most one output may be standard output (``-``)."""
    named = [option for option, value in outputs if value == "-"]
    if len(named) > 1:
        raise UsageError(f"{' and '.join(named)} cannot both be standard output (-)")


def cmd_calibrate(args) -> int:
    """Recompute the calibration and FAPs of an existing track from a chosen frame range."""
    _one_stdout(("-o", args.output), ("--fap", args.fap))
    document = read_track(args.track)
    animation = _animation(args)
    to_stdout, fap_stdout = args.output == "-", args.fap == "-"
    out = Path(args.output) if args.output else Path(args.track)  # in place by default
    fap = None if fap_stdout else args.fap
    table = mapping_source(animation.mapping)
    check_outputs([fap], [args.track, None if to_stdout else out, table])
    if not to_stdout:
        check_outputs([out], [table])
        check_writable(out)
    if fap:
        check_writable(fap)
    recalibrate(document, animation)
    stream = fap_stream(document, Path(document.get("source", "liptrack")).stem)
    if fap:
        write_fap(fap, stream)
    elif fap_stdout:
        sys.stdout.write(fap_text(stream))
    if to_stdout:
        sys.stdout.buffer.write(dumps(document) + b"\n")
        out = "standard output"
    else:
        write_track(out, document)
    sys.stdout.flush()
    cal = document["calibration"]
    print(
        f"{args.track}: calibrated on frames {cal['frames'][0]}-{cal['frames'][1]}, "
        f"MW0 {cal['MW0']:.1f} px, MNS0 {cal['MNS0']:.1f} px -> {out}",
        file=sys.stderr,
    )
    return 0


def cmd_bake(args) -> int:
    """Footage to animated rig files (USD, glTF, .fap, JSON, CSV) in one command."""
    from .bake import KINDS, bake  # USD and glTF writers: only for the commands that bake

    if _batch_mode(args):
        suffixes = [_suffix(s, "--out", KINDS) for s in args.out or [".usdc"]]
        options = {"rig_path": args.rig, "options": _options(args)}
        return _run_batch(args, "bake", suffixes, options, {"--face": args.face})
    args.input = args.input[0]
    footage = open_footage(args.input, fps=_fps(args.fps))
    face = _face_box(args.face, footage.path, footage.width, footage.height) if args.face else None
    outs = args.out or [footage.path.stem + ".usdc"]
    run = bake(
        footage,
        outs,
        rig_path=args.rig,
        options=_options(args, face),
        overlay=args.overlay,
        preview=args.preview,
        progress=not args.quiet,
    )
    print(_summary(run.track, None), file=sys.stderr)
    for path in run.written:
        print(f"  wrote {path}", file=sys.stderr)
    written = {os.path.realpath(p) for p in run.written}
    missing = [
        str(p)
        for p in [*outs, args.preview, args.overlay]
        if p is not None and os.path.realpath(p) not in written
    ]
    if missing and not run.track.cancelled:
        why = run.track.warning or "nothing to animate"
        print(f"liptrack: {', '.join(missing)} not written: {why}", file=sys.stderr)
        return EXIT_INPUT
    if run.track.warning:
        print(f"liptrack: warning: {run.track.warning}", file=sys.stderr)
    return 0


def _address(text: str, default_port: int) -> tuple[str, int]:
    host, _, port = text.rpartition(":") if ":" in text else (text, "", str(default_port))
    try:
        port = int(port)
    except ValueError:
        raise UsageError(f"{text!r}: expected HOST:PORT, e.g. 127.0.0.1:{default_port}") from None
    if not 0 < port < 65536:
        raise UsageError(f"{text!r}: the port must be 1..65535")
    return host or "127.0.0.1", port


def cmd_live(args) -> int:
    """Track a camera or a video and stream its FAPs to a receiver."""
    import numpy as np

    from .live import CameraFrames, send

    if (args.camera is None) == (args.video is None):
        raise UsageError("give --camera N or --video FILE")
    if args.frames is not None and args.frames < 1:
        raise UsageError(f"--frames {args.frames}: must be at least 1")
    from .live import resolve

    address = resolve(_address(args.to, LIVE_PORT))  # an unknown host fails here, before any work
    frames = CameraFrames(args.camera) if args.camera is not None else open_footage(args.video)
    options = _options(args)
    stats = send(
        frames,
        address,
        realtime=args.realtime or args.camera is not None,
        limit=args.frames or 0,
        params=options.feedback,
        mirrored=options.animation.mirrored,
        frame_range=options.animation.frame_range,
        calibration=options.animation.calibration,
    )
    work = np.array(stats["work_ms"]) if stats["work_ms"] else np.zeros(1)
    print(
        f"liptrack live: {stats['frames']} frames to {address[0]}:{address[1]}, "
        f"{stats['bit_rate'] / 1000:.2f} kbit/s in all (FAP frames {stats['fap_bit_rate'] / 1000:.2f}), "
        f"{stats['answered']} ROI requests answered; tracking {np.median(work):.1f} ms a frame (median)",
        file=sys.stderr,
    )
    return 0


def cmd_receive(args) -> int:
    """Receive a FAP stream, check it, ask back for ROIs, and record it."""
    import numpy as np

    from .live import Receiver, receive, write_takes

    for name in ("seconds", "idle"):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value > 0):
            raise UsageError(f"--{name} {value}: must be a finite number of seconds above 0")
    if not 0 <= args.port < 65536:
        raise UsageError(f"--port {args.port}: the port must be 0..65535 (0: any free one)")
    for path, suffixes in ((args.out, (".fap",)), (args.usd, (".usd", ".usda", ".usdc"))):
        if path:
            check_writable(path)
            if Path(path).suffix.lower() not in suffixes:
                raise UsageError(f"{path}: the suffix must be {' or '.join(suffixes)}")
    receiver = Receiver(port=args.port, host=args.host, check=not args.no_check)
    print(f"liptrack receive: listening on {args.host}:{receiver.port}", file=sys.stderr)
    receive(receiver, seconds=args.seconds, idle=args.idle)
    written = write_takes(receiver, fap=args.out, usd=args.usd)
    for take in receiver.takes:
        latency = np.array(list(take.latency_ms.values())) if take.latency_ms else np.zeros(1)
        print(
            f"  take {take.session:08x}: {len(take.frames)} frames (up to #{take.highest}), "
            f"{take.duplicates} duplicates, {len(take.corrected)} corrected by ROI answers, "
            f"from {take.address[0]}:{take.address[1]}, "
            f"latency {np.median(latency):.1f} ms median",
            file=sys.stderr,
        )
    if receiver.dropped:
        reasons = ", ".join(f"{n} {why}" for why, n in receiver.dropped.most_common(3))
        print(f"  dropped {sum(receiver.dropped.values())} packets ({reasons})", file=sys.stderr)
    for path in written:
        print(f"  wrote {path}", file=sys.stderr)
    return 0


def cmd_build_loops(args) -> int:
    """Compile the chain's loops ahead of time (kernels.build): a job then starts without
    numba. Where that cannot be done (no C compiler), numba's JIT still does the work."""
    import time
    import warnings

    from ..analysis import kernels

    start = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numba's notice that its ahead-of-time compiler is to go
            path = kernels.build()
    except Exception as exc:  # noqa: BLE001 - whatever stops the build, the JIT remains
        print(
            f"liptrack: the loops were not built ({type(exc).__name__}: {exc}); "
            "numba's JIT compiles them at a job's start instead",
            file=sys.stderr,
        )
        return EXIT_INPUT
    print(f"built the tracker's loops into {path} in {time.perf_counter() - start:.0f} s")
    return 0


def cmd_demo(args) -> int:
    """The README's main job: bake the bundled sample clip onto the default rig, with
    pictures to look at."""
    from .bake import bake

    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    footage = open_footage(sample_clip())
    stem = folder / "carphone"
    outs = [stem.with_suffix(s) for s in (".usdc", ".glb", ".fap", ".csv")] + [folder / "carphone.track.json"]
    run = bake(
        footage,
        outs,
        overlay=folder / "carphone_overlay.mp4",
        preview=folder / "carphone_rig.png",
        stages=folder / "carphone_stages.png",
        progress=True,
    )
    print(_summary(run.track, None), file=sys.stderr)
    for path in run.written:
        print(f"  wrote {path}", file=sys.stderr)
    return 0


def _animation_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--calibration",
        metavar="FIRST:LAST",
        help="neutral (closed mouth) frames, inclusive (default: the first closed-mouth frames)",
    )
    p.add_argument(
        "--mirrored", action="store_true", help="selfie footage: the face's own left is on the image's left"
    )
    p.add_argument(
        "--time-constant",
        type=float,
        default=TIME_CONSTANT,
        metavar="S",
        help=f"animation filter time constant in seconds (default {TIME_CONSTANT}; 0: no filter)",
    )
    p.add_argument(
        "--mapping",
        default="default",
        metavar="NAME|TABLE.json",
        help="FAPs to shape-key weights: 'default' (the default rig), 'arkit', or a mapping table file",
    )
    p.add_argument(
        "--gain",
        action="append",
        metavar="CHANNEL=G",
        help="scale one channel of the mapping (repeatable), e.g. --gain jawOpen=1.2",
    )
    p.add_argument(
        "--damping", type=float, default=DAMPING, help=f"animation filter damping factor (default {DAMPING})"
    )


def _feedback_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--no-feedback",
        action="store_true",
        help="do not check the points against the 3-D model (the feedback loop is on by default)",
    )
    p.add_argument(
        "--feedback-threshold",
        type=float,
        metavar="MNS",
        help=f"distance to the model beyond which a point is bad, MNS (default {FeedbackParams().threshold})",
    )


def _smoothing_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--no-smoothing",
        action="store_true",
        help="write each frame's points as the chain and the loop found them (by default a video's points "
        "are smoothed over time: a median of three frames, then weights 1/4, 1/2, 1/4)",
    )
    p.add_argument(
        "--both-ways",
        action="store_true",
        help="look at every frame of a video mirrored too and average the two mouths, as a photo is "
        "(a second chain run a frame; on the dev clips their median error 5.3 -> 4.9 %%)",
    )
    p.add_argument(
        "--one-way",
        action="store_true",
        help="look at a video's frames only as they are: by default a first sight and a mouth the face "
        "doubts are looked at mirrored too (about half the frames); faster, less sure",
    )


FACE_HELP = (
    "the face to track, as a box in pixels: the detected face it overlaps most, or this box itself "
    "when none is found in it (a box reaching outside the frames is clipped; write "
    "--face=-10,20,200,240 for one starting left of the frame)"
)


def _batch_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("batches", "many takes, one set of outputs each (see the README)")
    g.add_argument("--out-dir", metavar="DIR", help="a batch: each take's outputs go here, named after it")
    g.add_argument("--jobs", type=int, metavar="N", help="takes at once on this machine (default: its cores)")
    g.add_argument("--force", action="store_true", help="redo takes whose outputs are up to date")
    g.add_argument(
        "--cluster", metavar="ADDRESS", help="run the takes on a Dask cluster (tcp://scheduler:8786)"
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="liptrack", description=__doc__.splitlines()[0].replace("``", ""))
    sub = parser.add_subparsers(dest="command", required=True)
    t = sub.add_parser("track", help="track the lips in a video, an image or a folder of images")
    t.add_argument(
        "input",
        nargs="+",
        help="video file, image file, or folder of images; several (or folders of takes, "
        "list files) with --out-dir",
    )
    t.add_argument(
        "-o",
        "--output",
        help="track JSON to write (default: INPUT_NAME.track.json here; - for standard output)",
    )
    t.add_argument("--face", metavar="X,Y,W,H", help=FACE_HELP)
    t.add_argument(
        "--overlay", metavar="OUT.mp4|OUT.png", help="draw box, contours and points on the footage"
    )
    t.add_argument(
        "--debug", metavar="DIR", help="write every stage as pictures (U, classes, M, box, snakes)"
    )
    t.add_argument("--fps", type=float, help="frame rate for image folders (default 25)")
    t.add_argument(
        "--stills", action="store_true", help="the images are unrelated photos: no tracking between them"
    )
    t.add_argument(
        "--fap", metavar="OUT.fap", help="write the FAP stream as an MPEG-4 .fap file (- for standard output)"
    )
    _animation_options(t)
    _feedback_options(t)
    _smoothing_option(t)
    t.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    _batch_options(t)
    t.set_defaults(func=cmd_track)
    c = sub.add_parser("calibrate", help="recompute the neutral and the FAPs of a track from chosen frames")
    c.add_argument("track", help="a liptrack.track/1 JSON file")
    c.add_argument(
        "-o", "--output", help="where to write the updated track (default: in place; - for standard output)"
    )
    c.add_argument(
        "--fap", metavar="OUT.fap", help="also write the FAP stream as a .fap file (- for standard output)"
    )
    _animation_options(c)
    c.set_defaults(func=cmd_calibrate)
    b = sub.add_parser("bake", help="track a video and write the animated rig: USD, glTF, .fap, JSON, CSV")
    b.add_argument(
        "input",
        nargs="+",
        help="video file or folder of images; several (or folders of takes, list files) with --out-dir",
    )
    b.add_argument(
        "--out",
        action="append",
        metavar="FILE",
        help="output, by suffix: .usd .usda .usdc .glb .gltf .fap .json .csv (repeatable; "
        "default INPUT_NAME.usdc here); with --out-dir, each take's suffix (--out .glb)",
    )
    b.add_argument("--rig", metavar="RIG.usd", help="the rig to animate (default: the default head)")
    b.add_argument("--overlay", metavar="OUT.mp4", help="also draw the tracking over the footage")
    b.add_argument("--preview", metavar="OUT.png", help="a few frames next to the posed rig")
    b.add_argument("--face", metavar="X,Y,W,H", help=FACE_HELP)
    b.add_argument("--fps", type=float, help="frame rate for image folders (default 25)")
    _animation_options(b)
    _feedback_options(b)
    _smoothing_option(b)
    b.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    _batch_options(b)
    b.set_defaults(func=cmd_bake)
    lv = sub.add_parser("live", help="track a camera or a video and stream FAPs to a receiver (UDP)")
    lv.add_argument("--camera", type=int, metavar="N", help="camera number (OpenCV)")
    lv.add_argument("--video", metavar="FILE", help="a video instead of a camera")
    lv.add_argument("--realtime", action="store_true", help="replay the video at its frame rate")
    lv.add_argument("--to", default=f"127.0.0.1:{LIVE_PORT}", metavar="HOST:PORT", help="the receiver")
    lv.add_argument("--frames", type=int, help="stop after this many frames")
    _animation_options(lv)
    _feedback_options(lv)
    lv.set_defaults(func=cmd_live)
    rv = sub.add_parser("receive", help="receive a FAP stream, check it, ask for ROIs, record .fap/USD")
    rv.add_argument("--port", type=int, default=LIVE_PORT)
    rv.add_argument("--host", default="127.0.0.1", help="address to listen on (0.0.0.0: every interface)")
    rv.add_argument("--out", metavar="TAKE.fap", help="record each take as .fap")
    rv.add_argument("--usd", metavar="TAKE.usdc", help="record each take on the default rig as USD")
    rv.add_argument("--seconds", type=float, help="stop after this long (default: when the stream stops)")
    rv.add_argument("--idle", type=float, default=3.0, help="a stream silent this long has ended")
    rv.add_argument("--no-check", action="store_true", help="do not check frames nor ask for ROIs")
    rv.set_defaults(func=cmd_receive)
    d = sub.add_parser("demo", help="bake the bundled carphone clip: USD, GLB, .fap, overlay, preview")
    d.add_argument("--out", default="out/demo", help="folder for the outputs (default out/demo)")
    d.set_defaults(func=cmd_demo)
    bl = sub.add_parser(
        "build-loops",
        help="compile the tracker's loops ahead of time, so that a job starts without numba (make does it)",
    )
    bl.set_defaults(func=cmd_build_loops)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    # SIGTERM (a job killed, a session closed) ends the run as Ctrl-C does: the frames done are
    # written and no temporary file is left behind (see interrupts.py).
    interrupts.install()
    # FFmpeg, inside OpenCV, writes its own lines about damaged frames; the command line
    # reports input problems itself, one line each. (Set the variable to see FFmpeg's.)
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    try:
        return args.func(args)
    except UsageError as exc:
        print(f"liptrack: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except LiptrackError as exc:  # the input's problem; anything else is a bug and shows as one
        print(f"liptrack: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except OSError as exc:
        name = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"liptrack: {name}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_INPUT
    except CancelledEarly:
        print("liptrack: cancelled before the first frame; nothing was written", file=sys.stderr)
        return EXIT_CANCELLED
    except Cancelled as exc:
        done = (
            f"after {exc.frames} frames; their outputs were written"
            if exc.frames
            else ("before the first frame was done; the track file holds no frame")
        )
        print(f"liptrack: cancelled {done}", file=sys.stderr)
        return EXIT_CANCELLED
    except KeyboardInterrupt:
        print("liptrack: cancelled; the frames done so far were written", file=sys.stderr)
        return EXIT_CANCELLED


def run() -> None:
    """The ``liptrack`` command: main(), then out without the interpreter's teardown, which
    spends a quarter of a second unloading numba's compiled code after every output was
    written and closed. (A batch's process pool leaves the normal way: its queues'
    semaphores are released by their finalisers.)"""
    code = main()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except OSError:  # a closed pipe: nothing more to say
        code = code or EXIT_INPUT
    if "multiprocessing.resource_tracker" in sys.modules or "distributed" in sys.modules:
        sys.exit(code)
    os._exit(code)


if __name__ == "__main__":
    run()

"""Command line: ``liptrack track`` and ``liptrack demo``.

Every error a user can cause is one line on stderr and a non-zero exit status,
never a traceback; outputs are written atomically, so none is left half-written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .atomic import OutputError
from .footage import FootageError, open_footage, sample_clip
from .session import TrackOutputs, track_footage
from .tracker import TrackerParams
from .trackfile import TrackFileError

EXIT_USAGE, EXIT_INPUT, EXIT_CANCELLED = 2, 1, 130


class UsageError(Exception):
    pass


def _face_box(text: str, path: Path, width: int, height: int) -> tuple[int, int, int, int]:
    try:
        x, y, w, h = (int(round(float(v))) for v in text.split(","))
    except ValueError:
        raise UsageError(f"--face {text!r}: expected X,Y,W,H in pixels, e.g. 80,60,160,160") from None
    if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > width or y + h > height:
        raise UsageError(f"--face {text}: the box is outside the {width}x{height} frames of {path}")
    return (x, y, w, h)


def _summary(run, out: Path | None) -> str:
    frames = run.document["frames"]
    tracked = sum(f["status"] == "tracked" for f in frames)
    where = f" -> {out}" if out else ""
    note = " (cancelled: partial results kept)" if run.cancelled else ""
    return f"{run.document['source']}: {tracked}/{len(frames)} frames tracked{where}{note}"


def cmd_track(args) -> int:
    footage = open_footage(args.input, fps=args.fps)
    face = _face_box(args.face, footage.path, footage.width, footage.height) if args.face else None
    out = Path(args.output) if args.output else Path(footage.path.stem + ".track.json")
    outputs = TrackOutputs(
        json=out,
        overlay=Path(args.overlay) if args.overlay else None,
        debug=Path(args.debug) if args.debug else None,
        sheet=Path(args.debug) / "stages.png" if args.debug else None,
    )
    run = track_footage(
        footage, TrackerParams(face=face), outputs, progress=not args.quiet, stills=args.stills
    )
    print(_summary(run, out), file=sys.stderr)
    return 0


def cmd_demo(args) -> int:
    """The README's main job: track the bundled sample clip and write pictures to look at."""
    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    footage = open_footage(sample_clip())
    outputs = TrackOutputs(
        json=folder / "carphone.track.json",
        overlay=folder / "carphone_overlay.mp4",
        sheet=folder / "carphone_stages.png",
    )
    run = track_footage(footage, TrackerParams(), outputs, progress=True)
    print(_summary(run, outputs.json), file=sys.stderr)
    for p in (outputs.overlay, outputs.sheet):
        print(f"  wrote {p}", file=sys.stderr)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="liptrack", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    t = sub.add_parser("track", help="track the lips in a video, an image or a folder of images")
    t.add_argument("input", help="video file, image file, or folder of images")
    t.add_argument("-o", "--output", help="track JSON to write (default: INPUT_NAME.track.json here)")
    t.add_argument("--face", metavar="X,Y,W,H", help="face box in pixels instead of the face detector")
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
    t.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=cmd_track)
    d = sub.add_parser("demo", help="track the bundled carphone clip and write JSON, overlay and stages")
    d.add_argument("--out", default="out/demo", help="folder for the outputs (default out/demo)")
    d.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except UsageError as exc:
        print(f"liptrack: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (FootageError, OutputError, TrackFileError, ValueError) as exc:
        print(f"liptrack: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except OSError as exc:
        name = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"liptrack: {name}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("liptrack: cancelled; the frames done so far were written", file=sys.stderr)
        return EXIT_CANCELLED


if __name__ == "__main__":
    sys.exit(main())

"""Bake a clip onto a face in Blender without its UI: the extension's own operators, run
synchronously (the same job the UI runs a slice at a time).

    blender -b --factory-startup --python scripts/bake.py -- --clip CLIP --out FILE.blend|.usd|.glb ...
    python scripts/bake.py --clip CLIP --out FILE.blend ...          (with the bpy module)

Options: ``--rig RIG.usd`` (a face of your own, with ``--mapping TABLE.json`` for its keys;
default: the default head), ``--calibration FIRST:LAST``, ``--no-feedback``,
``--frame-start N`` (the scene frame of the clip's first frame, default 1). Several
``--out``: a .blend, USD (.usd/.usda/.usdc), glTF (.glb/.gltf) or .fap. Uses the installed
extension when it is enabled, else the add-on from this checkout.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SUFFIXES = {".blend", ".usd", ".usda", ".usdc", ".glb", ".gltf", ".fap"}


def parse(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="bake.py", description=__doc__.splitlines()[0])
    ap.add_argument("--clip", required=True, help="the footage (a video file)")
    ap.add_argument("--out", action="append", required=True, help="output file (repeatable)")
    ap.add_argument("--rig", help="a face as USD (default: the default head)")
    ap.add_argument("--mapping", help="mapping table for the rig's keys (default: the default rig's)")
    ap.add_argument("--calibration", metavar="FIRST:LAST", help="neutral frames (default: automatic)")
    ap.add_argument("--no-feedback", action="store_true", help="no feedback loop")
    ap.add_argument("--frame-start", type=int, default=1, help="scene frame of the clip's first frame")
    args = ap.parse_args(argv)
    for out in args.out:
        if Path(out).suffix.lower() not in SUFFIXES:
            ap.error(f"{out}: unknown output type (use one of {', '.join(sorted(SUFFIXES))})")
        if not Path(out).resolve().parent.is_dir():
            ap.error(f"{out}: the folder does not exist")
    if not Path(args.clip).is_file():
        ap.error(f"{args.clip}: no such file")
    return args


def ensure_addon():
    """The extension's operators: the installed one if enabled, else this checkout's."""
    import bpy

    if not hasattr(bpy.types.Scene, "liptrack"):
        # Blender's own Python (blender -b -P) has neither the core nor the extension installed.
        for path in (ROOT, ROOT / "addon"):
            if str(path) not in sys.path:
                sys.path.insert(0, str(path))
        import liptrack_blender

        liptrack_blender.register()


def bake(args: argparse.Namespace) -> list[str]:
    import bpy

    if bpy.app.background and not bpy.data.filepath:
        bpy.ops.wm.read_factory_settings(use_empty=True)
    ensure_addon()
    scene = bpy.context.scene
    settings = scene.liptrack
    clip = bpy.data.movieclips.load(str(Path(args.clip).resolve()))
    clip.frame_start = args.frame_start
    settings.clip = clip
    settings.feedback = not args.no_feedback
    if args.mapping:
        settings.mapping, settings.mapping_file = "CUSTOM", str(Path(args.mapping).resolve())
    if args.calibration:
        first, last = (int(v) for v in args.calibration.split(":"))
        settings.calibration_start, settings.calibration_end = first, last
    if args.rig:
        before = set(bpy.data.objects)
        bpy.ops.wm.usd_import(filepath=str(Path(args.rig).resolve()))
        faces = [o for o in bpy.data.objects if o not in before and o.type == "MESH" and o.data.shape_keys]
        if not faces:
            raise RuntimeError(f"{args.rig}: no mesh with shape keys")
        settings.target = faces[0]
    else:
        _run(bpy.ops.liptrack.add_rig)
    scene.frame_start = args.frame_start
    _run(bpy.ops.liptrack.track)
    _run(bpy.ops.liptrack.bake)
    scene.frame_end = args.frame_start + clip.frame_duration - 1
    written = []
    for out in args.out:
        path = str(Path(out).resolve())
        if path.endswith(".blend"):
            bpy.ops.wm.save_as_mainfile(filepath=path)
        else:
            _run(bpy.ops.liptrack.export, filepath=path)
        written.append(path)
    return written


def _run(op, **kwargs) -> None:
    if op(**kwargs) != {"FINISHED"}:
        raise RuntimeError(f"{op.idname_py()} did not finish")


def main(argv: list[str]) -> int:
    args = parse(argv)
    t0 = time.perf_counter()
    try:
        written = bake(args)
    except (RuntimeError, OSError) as exc:
        print(f"bake.py: {exc}", file=sys.stderr)
        return 1
    for path in written:
        print(f"wrote {path}", file=sys.stderr)
    print(f"bake.py: {args.clip} baked in {time.perf_counter() - t0:.2f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    sys.exit(main(argv))

"""Footage to animated rig files in one call: track, calibrate, convert, filter, correct
through the feedback loop, and write USD, glTF, .fap, the track JSON and a CSV.

Everything a bake will write is checked before any frame is tracked (known file types,
writable folders, a rig with the keys the mapping drives), so a bad argument costs no
time and leaves nothing behind. Frames are streamed; every file is written atomically.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..atomic import OutputError, atomic_path, check_outputs, check_writable
from ..io.export import (
    GLTF_SUFFIXES,
    USD_SUFFIXES,
    Animation,
    check_shapes,
    sublayer,
    write_animation,
    write_csv,
)
from ..io.footage import Footage
from ..loop.feedback import FeedbackParams
from ..model.faps import AnimationParams
from ..model.retarget import Mapping, load_mapping, mapping_source
from ..model.rig import DEFAULT_RIG, Rig, load_rig
from .session import (
    Cancelled,
    RunOptions,
    TrackOutputs,
    TrackRun,
    check_overlay_path,
    check_picture_path,
    track_footage,
)

#: Output types by suffix.
KINDS = {**{s: "usd" for s in USD_SUFFIXES}, **{s: "gltf" for s in GLTF_SUFFIXES}, ".fap": "fap"}
KINDS.update({".json": "json", ".csv": "csv"})


@dataclass
class BakeRun:
    track: TrackRun
    animation: Animation | None
    written: list[Path] = field(default_factory=list)


def output_kind(path: str | os.PathLike) -> str:
    """The type of an output file from its suffix, or a clear error."""
    suffix = Path(path).suffix.lower()
    if suffix not in KINDS:
        known = ", ".join(sorted(KINDS))
        raise OutputError(f"{path}: unknown output type '{suffix or '(none)'}' (use one of {known})")
    return KINDS[suffix]


def rig_and_mapping(rig_path: str | os.PathLike | None, mapping: Mapping | str | None) -> tuple[Rig, Mapping]:
    """The rig to animate and the table that drives its keys, checked against each other.

    The default rig uses its own table; another rig uses ``mapping`` (a built-in name,
    a file, or a Mapping) and must have every key the table drives.
    """
    path = Path(rig_path) if rig_path else DEFAULT_RIG
    rig = load_rig(path)
    table = mapping if isinstance(mapping, Mapping) else load_mapping(mapping or "default")
    check_shapes(rig, Animation(table.names, np.zeros((0, len(table.names))), 25.0), str(path))
    return rig, table


def bake(
    footage: Footage,
    outputs: list[str | os.PathLike],
    rig_path: str | os.PathLike | None = None,
    options: RunOptions | None = None,
    overlay: str | os.PathLike | None = None,
    preview: str | os.PathLike | None = None,
    stages: str | os.PathLike | None = None,
    progress: bool = False,
    cancel: Callable[[], bool] | None = None,
    on_frame: Callable | None = None,
) -> BakeRun:
    """Track ``footage`` and write every file of ``outputs`` (their suffixes say what).

    ``options`` (RunOptions): the tracker, the animation (calibration range, mirroring,
    dynamics, mapping: a bake always animates) and the feedback loop (on unless given off);
    ``overlay`` is the tracking drawn over the footage; ``preview`` a picture of a few
    frames next to the rig posed with their weights; ``stages`` a contact sheet of the
    analysis stages (the paper's figures 2-5); ``cancel`` and ``on_frame`` as for
    track_footage.
    """
    options = options or RunOptions()
    animation = options.animation or AnimationParams()
    texts = [p for p in outputs if Path(p).suffix.lower() == ".usda"]
    usda = [sublayer(p) for p in texts]
    for text, layer in zip(texts, usda, strict=True):
        if any(os.path.realpath(layer) == os.path.realpath(p) for p in outputs):
            raise OutputError(f"{layer}: the rig sublayer of {text} goes there; it cannot be an output too")
    check_outputs(
        [*outputs, *usda, overlay, preview, stages],
        [getattr(footage, "path", None), rig_path, mapping_source(animation.mapping)],
    )
    kinds = [(check_writable(p), output_kind(p)) for p in outputs]
    for path, _ in kinds:
        if path.suffix.lower() == ".usda":  # its rig goes in a binary sublayer beside it
            check_writable(sublayer(path))
    if overlay is not None:
        check_overlay_path(overlay)
    for picture in (preview, stages):
        if picture is not None:
            check_picture_path(picture)
    rig, table = rig_and_mapping(rig_path, animation.mapping)
    animation = replace(animation, mapping=table)
    feedback = FeedbackParams() if options.feedback is None else options.feedback
    options = replace(options, animation=animation, feedback=feedback, stills=False)
    by_kind = {k: p for p, k in kinds}
    track = track_footage(
        footage,
        options,
        TrackOutputs(
            json=by_kind.get("json"),
            overlay=Path(overlay) if overlay else None,
            fap=by_kind.get("fap"),
            sheet=Path(stages) if stages else None,
        ),
        progress=progress,
        cancel=cancel,
        on_frame=on_frame,
        rig=rig,
        reraise=False,  # a Ctrl-C still writes the animation of the frames done
    )
    written = [p for p, k in kinds if k in ("json", "fap") and p.exists()]
    written += [Path(p) for p in (overlay, stages) if p is not None and Path(p).exists()]
    if "calibration" not in track.document:
        if track.interrupted:
            raise Cancelled(len(track.document["frames"]))
        return BakeRun(track, None, written)
    anim = Animation.from_document(track.document)
    steps = [(p, k) for p, k in kinds if k in ("usd", "gltf", "csv")]
    bar = None
    if progress and steps:
        from tqdm import tqdm

        bar = tqdm(total=len(steps), file=sys.stderr, unit="file", desc="writing", leave=False)
    for path, kind in steps:
        if kind == "csv":
            write_csv(path, track.document)
            written.append(path)
        else:
            written += write_animation(path, rig, anim)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    if preview is not None:
        write_preview(preview, footage, track, rig)
        written.append(Path(preview))
    if track.interrupted:
        raise Cancelled(len(track.document["frames"]))
    return BakeRun(track, anim, written)


def write_preview(path: str | os.PathLike, footage: Footage, run: TrackRun, rig: Rig, count: int = 4) -> None:
    """Footage next to the rig posed with that frame's weights, on telling frames: the
    neutral, the widest jaw opening, the strongest smile and the middle of the clip."""
    import cv2

    from ..viz.overlay import rig_sheet

    frames = run.document["frames"]
    if not frames or "weights" not in frames[0]:
        return
    jaw = [f.get("faps", {}).get("3", 0) for f in frames]
    smile = [f.get("faps", {}).get("59", 0) + f.get("faps", {}).get("60", 0) for f in frames]
    chosen = sorted({0, int(np.argmax(jaw)), int(np.argmax(smile)), len(frames) // 2})[:count]
    results = {r.frame: r for r in run.results}
    picked = []
    for frame in footage:
        if frame.index in chosen and frame.image is not None:  # (None: an unreadable picture)
            picked.append(
                (frame.index, frame.image, results.get(frame.index), frames[frame.index]["weights"])
            )
        if frame.index >= chosen[-1]:
            break
    with atomic_path(path) as tmp:
        cv2.imwrite(tmp, rig_sheet(picked, rig))

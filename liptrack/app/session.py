"""Track a whole input: the loop shared by the command line, scripts and Blender.

Frames are streamed (never all held in memory); the overlay video is written as
frames go by; every output is written atomically; a cancel (Ctrl-C, or the
``cancel`` callback) keeps the frames done so far.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..analysis.corners import reported_corners
from ..analysis.kernels import worth_compiling
from ..analysis.tracker import FrameResult, Tracker, TrackerParams, compile_loops
from ..atomic import OutputError, atomic_path, check_outputs, check_writable
from ..io.fapfile import fap_stream, write_fap
from ..io.footage import Footage, listed
from ..io.trackfile import track_document, write_track
from ..loop.feedback import FeedbackLoop, FeedbackParams
from ..model.calibration import CalibrationError
from ..model.dynamics import PointSmoother
from ..model.faps import AnimationParams, add_faps
from ..model.lipmodel import ModelError
from ..model.retarget import Mapping, load_mapping, mapping_source
from ..viz.overlay import draw_result, enlargement, stage_images, stages_sheet
from . import interrupts

#: The videos an overlay can be (the containers OpenCV writes here).
VIDEO_OUT_SUFFIXES = {".mp4", ".avi", ".mov", ".mkv", ".m4v"}
IMAGE_OUT_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}
DEFAULT_ANIMATION = AnimationParams()
DEFAULT_FEEDBACK = FeedbackParams()
#: Frames shown in the contact sheet of stages.
SHEET_FRAMES = 6


@dataclass
class TrackOutputs:
    json: Path | None = None
    overlay: Path | None = None
    debug: Path | None = None
    sheet: Path | None = None
    fap: Path | None = None


@dataclass
class TrackRun:
    document: dict
    results: list[FrameResult] = field(default_factory=list)
    cancelled: bool = False
    warning: str | None = None
    interrupted: bool = False  # cancelled by Ctrl-C (re-raised unless asked not to)


class _OverlayWriter:
    """Overlay output: a video written frame by frame, or one picture (the first frame)."""

    def __init__(self, path: Path, fps: float, size: tuple[int, int]):
        self.path = path
        self.size = tuple(size)
        self.is_video = path.suffix.lower() in VIDEO_OUT_SUFFIXES
        self._stack = contextlib.ExitStack()
        self._tmp = self._stack.enter_context(atomic_path(path))
        self._writer = None
        self._written = False
        if self.is_video:
            self._writer = cv2.VideoWriter(self._tmp, cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
            if not self._writer.isOpened():
                self._stack.close()
                raise OSError(f"{path}: OpenCV cannot write a video here")

    def add(self, image: np.ndarray) -> None:
        if self._writer is not None:
            # A folder's pictures may differ in size; a video's frames may not (OpenCV drops
            # a frame of another size without a word), so each is fitted into the first's.
            if image.shape[1::-1] != self.size:
                image = _letterbox(image, self.size)
            self._writer.write(image)
        elif not self._written:
            if not cv2.imwrite(self._tmp, image):
                raise OSError(f"{self.path}: OpenCV cannot write this picture format")
        self._written = True

    def close(self, ok: bool = True) -> str | None:
        """Finish the file (``ok``) or drop it; returns why it could not be made, if so."""
        if self._writer is not None:
            self._writer.release()
        problem = None
        if ok and self._written and self._writer is not None and not _decodes(self._tmp):
            # OpenCV's writer says nothing when the disk fills: read the file back.
            problem = f"{self.path}: not written: the video OpenCV wrote does not decode (a full disk?)"
        if ok and self._written and problem is None:
            self._stack.close()
        else:
            self._stack.__exit__(RuntimeError, RuntimeError("cancelled"), None)
        return problem


def _decodes(path: str) -> bool:
    capture = cv2.VideoCapture(path)
    try:
        return capture.isOpened() and capture.read()[0]
    finally:
        capture.release()


def _letterbox(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``image`` scaled to fit ``size`` (width, height), centred on black."""
    w, h = size
    scale = min(w / image.shape[1], h / image.shape[0])
    fw, fh = max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale))
    out = np.zeros((h, w, 3), np.uint8)
    x0, y0 = (w - fw) // 2, (h - fh) // 2
    out[y0 : y0 + fh, x0 : x0 + fw] = cv2.resize(image, (fw, fh), interpolation=cv2.INTER_AREA)
    return out


def check_overlay_path(path: str | os.PathLike) -> Path:
    path = check_writable(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_OUT_SUFFIXES | IMAGE_OUT_SUFFIXES:
        known = ", ".join(sorted(VIDEO_OUT_SUFFIXES | IMAGE_OUT_SUFFIXES))
        raise OutputError(f"{path}: unknown overlay type '{suffix}' (use one of {known})")
    return path


class Cancelled(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM) stopped a run after ``frames`` frames, whose outputs were written."""

    def __init__(self, frames: int):
        super().__init__(frames)
        self.frames = frames


class CancelledEarly(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM) before the first frame was done: nothing was written."""


def check_picture_path(path: str | os.PathLike) -> Path:
    """A picture output (a preview, a contact sheet): writable, with a suffix OpenCV writes."""
    path = check_writable(path)
    suffix = path.suffix.lower()
    if suffix not in IMAGE_OUT_SUFFIXES:
        known = ", ".join(sorted(IMAGE_OUT_SUFFIXES))
        raise OutputError(f"{path}: a picture needs one of the suffixes {known}, not '{suffix}'")
    return path


@dataclass(frozen=True)
class RunOptions:
    """How a run tracks and animates, one object for the command line, bake, batches and
    the Blender extension: the tracker's parameters, the animation (calibration range,
    mirroring, dynamics, mapping; None: no FAPs), the feedback loop (None or
    ``enabled=False``: off), ``stills`` (unrelated photos: no state between them) and
    ``smoothing`` (a video's points and contours smoothed over time, dynamics.PointSmoother:
    the track file, the overlay and the FAPs read them; never for stills) and ``both_ways``
    (a video's frames looked at mirrored too, by a second tracker, the two mouths averaged
    as a photo's are: Tracker.with_mirrored_look; a second chain run a frame)."""

    tracker: TrackerParams = field(default_factory=TrackerParams)
    animation: AnimationParams | None = DEFAULT_ANIMATION
    feedback: FeedbackParams | None = DEFAULT_FEEDBACK
    stills: bool = False
    smoothing: bool = True
    both_ways: bool = False


@contextlib.contextmanager
def one_thread_per_library(opencv: bool = True):
    """numpy's BLAS and (with ``opencv``) OpenCV's parallel loops on one thread each for the
    block; after it, the caller's settings again. A video's job is one thread of small pieces
    of work (the chain's mouth-sized regions, the loop's few dozen keys), which a library's
    thread pool splits only to spin its threads between calls, taking the core the frames are
    decoded on (read_ahead) or another take's. Measured here: the 587-frame webcam clip
    3.95 -> 3.69 s and the 607-frame HD clip 6.54 -> 5.59 s with OpenCV's (medians of 6 and 4
    interleaved runs); BLAS's took a 2-process batch of 9 clips from 11.7 to 8.8 s. (A photo's
    time is mostly the face detector's network on the whole picture, which OpenCV's threads
    do share.)"""
    import cv2

    with contextlib.ExitStack() as limits:
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:  # not installed (Blender's extension does not bundle it)
            pass
        else:
            limits.enter_context(threadpool_limits(limits=1, user_api="blas"))
        if opencv:
            limits.callback(cv2.setNumThreads, cv2.getNumThreads())
            cv2.setNumThreads(1)
        yield


def track_footage(
    footage: Footage,
    options: RunOptions | None = None,
    outputs: TrackOutputs | None = None,
    progress: bool = False,
    on_frame: Callable[[FrameResult], None] | None = None,
    cancel: Callable[[], bool] | None = None,
    rig=None,
    model=None,
    caster=None,
    reraise: bool = True,
) -> TrackRun:
    """Track every frame of ``footage`` and write the requested outputs (a TrackJob run
    to the end in one go).

    ``on_frame`` sees each result as it comes; ``cancel`` returning True stops the
    run, which then writes what was done. Ctrl-C does the same and re-raises (unless
    ``reraise`` is False: then ``TrackRun.interrupted`` says so, for a caller that has
    more to write before it stops).
    ``options`` (RunOptions): the tracker, the animation (calibrate on the track and add
    FAPs, see faps.add_faps), the feedback loop that checks every frame against the 3-D
    model (``rig``, the default rig when None) and corrects bad points (see feedback.py;
    off for stills and a single picture), stills. ``model`` and ``caster`` give the loop
    its lip model and ray caster (Blender passes its own).
    When nothing can be calibrated (no tracked frame), the track has no FAPs and
    ``TrackRun.warning`` says why.
    """
    job = TrackJob(footage, options, outputs, progress, on_frame, cancel, rig, model, caster)
    try:
        with one_thread_per_library(opencv=footage.is_video):
            while not job.done:
                job.step()
    except KeyboardInterrupt:
        # Caught between frames: stop, write what was done, then stop the caller too.
        job.cancel()
        while not job.done:
            job.step()
        if job.result is None:  # interrupted while setting up: nothing was done nor written
            raise CancelledEarly from None
        job.result.cancelled = job.result.interrupted = True
        if reraise:
            raise Cancelled(len(job.result.document["frames"])) from None
    if job.result.interrupted and reraise:
        raise Cancelled(len(job.result.document["frames"]))
    return job.result


class TrackJob:
    """A tracking run taken a slice of time at a time, for a UI that must stay responsive
    (Blender's modal operator): ``step(seconds)`` tracks frames for about that long,
    ``cancel()`` makes the next step finish with the frames done, ``done`` and ``result``
    (a TrackRun) tell when it is over, ``frames_done`` / ``frame_count`` how far it is.
    The same loop runs the command line (track_footage), scripts and Blender."""

    def __init__(
        self,
        footage: Footage,
        options: RunOptions | None = None,
        outputs: TrackOutputs | None = None,
        progress: bool = False,
        on_frame: Callable[[FrameResult], None] | None = None,
        cancel: Callable[[], bool] | None = None,
        rig=None,
        model=None,
        caster=None,
    ):
        self.frame_count = footage.frame_count
        self.frames_done = 0
        self.done = False
        self.result: TrackRun | None = None
        self._cancelled = False
        self.limit = 0  # > 0: stop after this many frames, as a cancel would
        self._steps = _track_steps(
            footage,
            options or RunOptions(),
            outputs,
            progress,
            on_frame,
            cancel,
            rig,
            model,
            caster,
            self._stopped,
        )

    def _stopped(self) -> bool:
        return self._cancelled or bool(self.limit and self.frames_done >= self.limit)

    def cancel(self) -> None:
        self._cancelled = True

    def step(self, seconds: float = 0.05) -> None:
        import time

        end = time.perf_counter() + seconds
        try:
            while not self.done:
                self.frames_done = next(self._steps)
                if time.perf_counter() >= end:
                    return
        except StopIteration as stop:
            self.done, self.result = True, stop.value


def _track_steps(
    footage: Footage, options: RunOptions, outputs, progress, on_frame, cancel, rig, model, caster, stopped
):
    """The tracking loop as a generator: yields the number of frames done after each
    frame, returns the TrackRun (see track_footage for the arguments)."""
    params, stills, animation, feedback = options.tracker, options.stills, options.animation, options.feedback
    outputs = outputs or TrackOutputs()
    mapping = (animation or DEFAULT_ANIMATION).mapping
    check_outputs(
        [outputs.json, outputs.overlay, outputs.fap, outputs.sheet],
        [getattr(footage, "path", None), mapping_source(mapping)],
    )
    for p in (outputs.json, outputs.fap):
        if p is not None:
            check_writable(p)
    if outputs.sheet is not None and outputs.sheet.parent != outputs.debug:
        check_picture_path(outputs.sheet)
    if outputs.overlay is not None:
        check_overlay_path(outputs.overlay)
    if outputs.debug is not None:
        if outputs.debug.exists() and not outputs.debug.is_dir():
            raise OutputError(f"{outputs.debug}: --debug needs a folder, and this is a file")
        outputs.debug.mkdir(parents=True, exist_ok=True)
    want_stages = outputs.debug is not None or outputs.sheet is not None
    tracker = Tracker(params, debug=want_stages, fps=footage.fps)
    sheet_at = set(
        np.linspace(0, max(0, footage.frame_count - 1), min(SHEET_FRAMES, footage.frame_count))
        .round()
        .astype(int)
        .tolist()
    )
    overlay = None
    if outputs.overlay is not None:
        overlay = _OverlayWriter(outputs.overlay, footage.fps, (footage.width, footage.height))
    frames_json: list[dict] = []
    results: list[FrameResult] = []
    sheet: list = []
    cancelled = False
    interrupted = None
    bar = None
    loop = None
    warnings: list[str] = []
    unreadable: list[str] = []
    # One picture is its own neutral: the model calibrated on it can only agree with it, so
    # the loop (its rig, its model: most of a photo's time) has nothing to check.
    if feedback is not None and feedback.enabled and not stills and footage.frame_count > 1:
        anim = animation or DEFAULT_ANIMATION
        mapping = anim.mapping if isinstance(anim.mapping, Mapping) else load_mapping(anim.mapping)
        try:
            loop = FeedbackLoop(
                footage.width,
                footage.height,
                feedback,
                rig=rig,
                model=model,
                mirrored=anim.mirrored,
                frame_range=anim.frame_range,
                calibration=anim.calibration,
                mapping=mapping,
                caster=caster,
                # Only the overlay draws on the frames the loop held back (the stages are
                # the results' own): else it keeps the rows it reads (a 4K clip held 1.2 GB).
                whole_frames=overlay is not None,
            )
        except ModelError as exc:
            warnings.append(f"no feedback loop: {exc}")

    def emit(image: np.ndarray, result: FrameResult) -> None:
        """Outputs of one finished frame (the loop may hold frames back until the neutral)."""
        if result.points:  # the corners where annotations put them, once the loop has checked them
            result.points = reported_corners(result.points, params.corners)
        frames_json.append(result.to_json())
        if overlay is not None:
            corrected = {c.point for c in result.feedback or () if c.action != "kept"}
            overlay.add(draw_result(image, result, corrected))
        if result.stages is not None:
            if outputs.debug is not None:
                _write_stages(outputs.debug, result)
            if result.frame in sheet_at:
                sheet.append((result.frame, result.stages))
            result.stages = None  # do not hold the pictures
        results.append(result)
        if on_frame is not None:
            on_frame(result)

    photo = stills or footage.kind == "image"  # unrelated pictures: each one looked at both ways
    mirror = tracker.mirrored(footage.width) if options.both_ways and not photo else None
    # The loop checks each frame as the chain saw it; what is written is smoothed over time.
    smoother = PointSmoother() if options.smoothing and not photo else None

    def smoothed(ready):
        if smoother is None:
            return ready
        return [out for image, done in ready for out in smoother.push(image, done)]

    if worth_compiling(footage.frame_count):
        # Compiled (or loaded) before the first frame, which would otherwise stall silently,
        # and the bar with it; a short job runs them interpreted (kernels).
        with interrupts.deferred():  # numba calls back into Python: a stop waits for it
            compile_loops(
                (
                    lambda: print(
                        "compiling the tracker's loops (once after installing, about 10 s) ...",
                        file=sys.stderr,
                    )
                )
                if progress
                else None,
                warm_up=progress,
            )
    if progress and footage.is_video:
        from tqdm import tqdm

        bar = tqdm(total=footage.frame_count, file=sys.stderr, unit="frame", desc="tracking", leave=False)
    try:
        for count, frame in enumerate(footage):
            if stopped() or (cancel is not None and cancel()):
                cancelled = True
                break
            image = frame.image
            if image is None:  # a picture or a frame that cannot be read: lost, the run goes on
                source = None if footage.is_video else frame.source  # a video's frames have no file
                result = FrameResult(frame.index, frame.time, "lost", frame.problem, source=source)
                image = np.zeros((footage.height, footage.width, 3), np.uint8)
                unreadable.append(frame.source)
            elif photo:
                result = tracker.track_still(image, frame.index, frame.time, frame.source)
            else:
                result = tracker.track(image, frame.index, frame.time, frame.source)
                if mirror is not None:
                    result = tracker.with_look_of(mirror, image, result, frame.index, frame.time)
            ready = loop.push(image, result) if loop is not None else [(image, result)]
            for image, done in smoothed(ready):
                emit(image, done)
            if bar is not None:
                bar.update(1)
            yield count + 1
    except KeyboardInterrupt as exc:
        cancelled, interrupted = True, exc
    finally:
        if loop is not None:  # frames held for the neutral are checked and kept, even on cancel
            for image, done in smoothed(loop.finish()):
                emit(image, done)
        if smoother is not None:
            for image, done in smoother.finish():
                emit(image, done)
        if bar is not None:
            bar.close()
    document = track_document(
        footage.path.name,
        footage.width,
        footage.height,
        footage.fps,
        frames_json,
        **({"cancelled": True} if cancelled else {}),
        feedback=loop.describe() if loop is not None else {"enabled": False},
    )
    if overlay is not None:
        problem = overlay.close(ok=bool(frames_json))
        if problem:
            warnings.append(problem)
    if animation is not None and frames_json:
        try:
            a = animation
            add_faps(document, a.frame_range, a.mirrored, a.dynamics, a.mapping, a.calibration)
        except CalibrationError as exc:
            warnings.append(f"no FAPs: {exc}")
    if outputs.fap is not None and "calibration" in document:
        write_fap(outputs.fap, fap_stream(document, footage.path.stem))
    elif outputs.fap is not None and not any(w.startswith("no FAPs") for w in warnings):
        warnings.append("no FAPs: nothing was tracked")
    if unreadable:
        n = len(unreadable)
        what = "frame" if footage.is_video else "picture"
        warnings.append(
            f"{n} unreadable {what}{'s' if n > 1 else ''} kept as lost frames: {listed(unreadable)}"
        )
    warnings += footage.notes()
    warning = "; ".join(warnings) or None
    if outputs.json is not None:
        write_track(outputs.json, document)
    if outputs.sheet is not None and sheet:
        with atomic_path(outputs.sheet) as tmp:
            cv2.imwrite(tmp, stages_sheet(sheet))
    return TrackRun(document, results, cancelled, warning, interrupted is not None)


#: The --debug pictures' least height: the working region is a few tens of pixels tall.
DEBUG_HEIGHT = 240


def _write_stages(folder: Path, result: FrameResult) -> None:
    for name, pic in stage_images(result.stages, enlargement(result.stages, DEBUG_HEIGHT)).items():
        with atomic_path(folder / f"frame{result.frame:05d}_{name}.png") as tmp:
            cv2.imwrite(tmp, pic)

"""Batches of takes: many inputs, one set of outputs per take, on all cores or a cluster.

A batch is a list of takes (video files, image folders), found from files, folders of takes
and list files (``find_takes``). Each take runs as one ``bake`` (or ``track``) in a worker:
a process pool on this machine (``--jobs``), or the workers of a Dask cluster
(``--cluster ADDRESS``), both through the same ``concurrent.futures`` interface, so there is
one scheduler and it is not ours.

A take writes its files into a staging folder inside the output folder and moves them into
place only when it has finished: an output that exists is complete, a take stopped by
Ctrl-C leaves nothing, and a take whose outputs are newer than its inputs is skipped as up
to date (unless ``force``). A take that fails is reported and the others go on. The summary
(take, status, frames, lost, corrected, seconds) is printed as a table and written as JSON
and CSV beside the outputs.
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import signal
import sys
import time
import uuid
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..atomic import atomic_path, check_outputs
from ..errors import LiptrackError
from ..io.footage import IMAGE_SUFFIXES, VIDEO_SUFFIXES

#: Take lists: a text file, one path per line (relative to the list's folder; # comments).
LIST_SUFFIXES = {".txt", ".list"}
#: The summary's name in the output folder (.json and .csv).
SUMMARY = "liptrack-batch"
STAGING = ".liptrack-staging"
#: Workers report progress and look for a stop at most this often (a cluster's are network
#: round trips).
POLL_S = 0.25
STATUSES = ("done", "up to date", "failed", "cancelled")


class BatchError(LiptrackError):
    """A batch that cannot start (no takes, two takes of one name, a bad list file)."""


@dataclass(frozen=True)
class Take:
    name: str  # the outputs' stem: the file's or the folder's
    source: Path


@dataclass
class TakeJob:
    """One take's work, as it travels to a worker (picklable)."""

    take: Take
    command: str  # "bake" or "track"
    outputs: list[Path]  # every final path, in the output folder
    #: bake()'s keywords, or track_footage()'s options (RunOptions) as "options"; an overlay
    #: or preview is one of ``outputs``
    options: dict = field(default_factory=dict)
    fps: float | None = None


@dataclass
class TakeResult:
    take: str
    source: str
    status: str  # one of STATUSES
    frames: int = 0
    lost: int = 0
    corrected: int = 0
    seconds: float = 0.0
    message: str = ""
    outputs: list[str] = field(default_factory=list)


# ---------------------------------------------------------------- finding the takes


def _is_take_folder(folder: Path) -> bool:
    return any(p.suffix.lower() in IMAGE_SUFFIXES and p.is_file() for p in folder.iterdir())


def _takes_in(folder: Path) -> list[Path]:
    """A folder of takes: its videos and its sub-folders of images; a folder of images
    alone is one take."""
    videos = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES)
    folders = sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith("."))
    folders = [p for p in folders if _is_take_folder(p)]
    if videos or folders:
        return [*videos, *folders]
    if _is_take_folder(folder):
        return [folder]
    raise BatchError(f"{folder}: no takes in this folder (no video, no folder of images, no images)")


def _read_list(path: Path) -> list[Path]:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise BatchError(f"{path}: cannot read this take list ({exc})") from None
    entries = []
    for number, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        entry = Path(line) if Path(line).is_absolute() else path.parent / line
        if not entry.exists():
            raise BatchError(f"{path}, line {number}: {line}: no such file or folder")
        entries.append(entry)
    return entries


def find_takes(inputs: Iterable[str | os.PathLike]) -> list[Take]:
    """The takes named by ``inputs``: video files, image folders (one take each), folders of
    takes, and list files; in the order given, each once."""
    found: list[Path] = []

    def add(path: Path, depth: int = 0) -> None:
        if not path.exists():
            raise BatchError(f"{path}: no such file or folder")
        if path.is_dir():
            found.extend(_takes_in(path))
        elif path.suffix.lower() in LIST_SUFFIXES:
            if depth > 4:
                raise BatchError(f"{path}: take lists nested too deep (a list naming itself?)")
            for entry in _read_list(path):
                add(entry, depth + 1)
        else:
            found.append(path)

    for item in inputs:
        add(Path(item))
    takes: list[Take] = []
    named: dict[str, Path] = {}
    seen: set[str] = set()
    for path in found:
        key = os.path.realpath(path)
        if key in seen:
            continue
        seen.add(key)
        name = path.stem if path.is_file() else path.name
        if name in named:
            raise BatchError(f"two takes would write the same outputs, {name}.*: {named[name]} and {path}")
        named[name] = path
        takes.append(Take(name, path))
    if not takes:
        raise BatchError("no takes to process")
    return takes


def take_outputs(take: Take, out_dir: Path, suffixes: Iterable[str]) -> list[Path]:
    """A take's outputs: NAME + each suffix, in ``out_dir``."""
    return [out_dir / f"{take.name}{suffix}" for suffix in suffixes]


def _newest_input(take: Take, extra: Iterable[str | os.PathLike | None]) -> float:
    paths = [take.source, *(Path(p) for p in extra if p)]
    if take.source.is_dir():
        paths += [p for p in take.source.iterdir() if p.is_file()]
    return max(p.stat().st_mtime for p in paths if p.exists())


def up_to_date(job: TakeJob, extra_inputs: Iterable[str | os.PathLike | None] = ()) -> bool:
    """Whether every output of ``job`` exists and is newer than its footage (and than the
    rig and mapping table it was made with)."""
    if not all(p.is_file() for p in job.outputs):
        return False
    newest = _newest_input(job.take, extra_inputs)
    return min(p.stat().st_mtime for p in job.outputs) >= newest


# ---------------------------------------------------------------- the worker side


class _Channel:
    """How a worker reports a take's progress and learns that the batch was stopped."""

    poll_s = POLL_S  # at most this often

    def report(self, take: str, done: int, total: int) -> None: ...

    def stopped(self) -> bool:
        return False


class _PoolChannel(_Channel):
    """A process pool's: a queue and an event the pool's workers inherit."""

    def __init__(self, queue, stop):
        self.queue, self.stop = queue, stop

    def report(self, take, done, total):
        self.queue.put((take, done, total))

    def stopped(self):
        return self.stop.is_set()


@dataclass
class ClusterChannel(_Channel):
    """A Dask cluster's: a named queue and event on the scheduler (picklable by name)."""

    name: str
    #: A cluster's reports and stop checks are round trips to its scheduler, each holding
    #: the take up: once a second.
    poll_s = 1.0

    def _objects(self):
        from distributed import Event, Queue

        if not hasattr(self, "_queue"):
            self._queue, self._stop = Queue(self.name), Event(self.name)
        return self._queue, self._stop

    def report(self, take, done, total):
        self._objects()[0].put((take, done, total))

    def stopped(self):
        return self._objects()[1].is_set()

    def __getstate__(self):
        return {"name": self.name}


_pool_channel: _Channel = _Channel()


def _init_pool_worker(queue, stop) -> None:
    """A pool worker: Ctrl-C reaches the batch, which stops the takes through ``stop``
    (so a take is never killed while it moves its files into place)."""
    global _pool_channel
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _pool_channel = _PoolChannel(queue, stop)


def _heap_for_frames() -> None:
    """Undo, for a take, the allocator setting Dask's nanny starts its workers with
    (MALLOC_TRIM_THRESHOLD_=65536, to hand memory back to the system): it also stops glibc
    from raising its thresholds, so every frame's arrays are mapped and unmapped afresh,
    a sixth slower. Frame-sized blocks come from the heap again (glibc's own upper values)."""
    if "MALLOC_TRIM_THRESHOLD_" not in os.environ or not sys.platform.startswith("linux"):
        return
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:  # not glibc
        return
    m_trim_threshold, m_mmap_threshold = -1, -3
    libc.mallopt(m_mmap_threshold, 32 * 1024 * 1024)
    libc.mallopt(m_trim_threshold, 64 * 1024 * 1024)


def _make_staging(folder: Path, tries: int = 5) -> None:
    """A take's own staging folder, and the staging root above it where none is left: another
    take that has just finished removes the root when it is empty, which can fall between the
    root's creation and this folder's (the take then failed with "No such file or directory")."""
    for _ in range(tries - 1):
        try:
            folder.mkdir(parents=True)
            return
        except FileNotFoundError:
            continue
    folder.mkdir(parents=True)


def run_take(job: TakeJob, channel: _Channel | None = None) -> TakeResult:
    """Run one take (in a worker): its outputs staged, then moved into place when it has
    finished; any failure is the take's result, never the batch's end."""
    from ..io.footage import open_footage
    from ..names import TRACKED
    from .bake import bake
    from .session import TrackOutputs, track_footage

    channel = channel or _pool_channel
    _heap_for_frames()
    start = time.perf_counter()
    result = TakeResult(job.take.name, str(job.take.source), "failed")
    out_dir = job.outputs[0].parent
    staging = out_dir / STAGING / f"{job.take.name}-{uuid.uuid4().hex[:8]}"
    last = [0.0, False]  # the last poll's time and answer

    def stopped() -> bool:
        now = time.monotonic()
        if now - last[0] >= channel.poll_s:
            last[0], last[1] = now, channel.stopped()
        return last[1]

    try:
        footage = open_footage(job.take.source, fps=job.fps)
        done, reported = [0], [0.0]

        def on_frame(_result) -> None:
            done[0] += 1
            if time.monotonic() - reported[0] >= channel.poll_s or done[0] == footage.frame_count:
                reported[0] = time.monotonic()
                channel.report(job.take.name, done[0], footage.frame_count)

        _make_staging(staging)
        options = dict(job.options)
        singles = {options[k].name for k in ("overlay", "preview") if options.get(k)}
        for key in ("overlay", "preview"):  # staged as the rest
            if options.get(key):
                options[key] = staging / options[key].name
        staged = [staging / p.name for p in job.outputs if p.name not in singles]
        if job.command == "bake":
            run = bake(footage, staged, cancel=stopped, on_frame=on_frame, **options)
            track, written = run.track, run.written
        else:
            track = track_footage(
                footage, options["options"], TrackOutputs(json=staged[0]), cancel=stopped, on_frame=on_frame
            )
            written = [staged[0]] if staged[0].exists() else []
        frames = track.document["frames"]
        result.frames = len(frames)
        result.lost = sum(f["status"] not in TRACKED for f in frames)
        result.corrected = sum(f["status"] == "corrected" for f in frames)
        if track.cancelled:
            result.status, result.message = "cancelled", f"stopped after {len(frames)} frames; nothing kept"
            return result
        missing = sorted({p.name for p in job.outputs} - {p.name for p in written})
        for path in written:  # into place, each file whole (same file system: a rename)
            os.replace(path, out_dir / path.name)
            result.outputs.append(str(out_dir / path.name))
        if missing:
            result.message = f"{', '.join(missing)} not written: {track.warning or 'nothing to animate'}"
        else:
            result.status = "done"
            result.message = track.warning or ""
    except KeyboardInterrupt:
        result.status, result.message = "cancelled", "stopped; nothing kept"
    except (LiptrackError, OSError) as exc:  # the take's own problem, in its one line
        result.message = str(exc)
    except Exception as exc:  # a bug: this take fails, the batch goes on
        result.message = f"internal error: {type(exc).__name__}: {exc}"
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        try:
            (out_dir / STAGING).rmdir()  # when no other take is staging
        except OSError:
            pass
        result.seconds = round(time.perf_counter() - start, 2)
    return result


# ---------------------------------------------------------------- the batch side


def default_jobs() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


@dataclass
class BatchRun:
    results: list[TakeResult]
    cancelled: bool = False
    summary: list[Path] = field(default_factory=list)

    @property
    def failed(self) -> list[TakeResult]:
        return [r for r in self.results if r.status == "failed"]


def _cost(job: TakeJob) -> int:
    """About how long a take will take: its footage's bytes (a folder's images summed),
    which grow with its frames and their size; reading every container first would cost
    more on a batch of thousands."""
    source = job.take.source
    try:
        if source.is_dir():
            return sum(p.stat().st_size for p in source.iterdir() if p.is_file())
        return source.stat().st_size
    except OSError:
        return 0


def check_batch(jobs: list[TakeJob], out_dir: Path, inputs: Iterable[str | os.PathLike | None] = ()) -> None:
    """Before any work: no output of any take may be an input of any take (or the rig, the
    mapping table), a device or a link, or another output."""
    outputs = [p for job in jobs for p in job.outputs]
    outputs += [out_dir / f"{SUMMARY}{s}" for s in (".json", ".csv")]
    check_outputs(outputs, [*(job.take.source for job in jobs), *inputs])


def run_batch(
    jobs: list[TakeJob],
    out_dir: Path,
    n_jobs: int | None = None,
    cluster: str | None = None,
    force: bool = False,
    extra_inputs: Iterable[str | os.PathLike | None] = (),
    progress: bool = False,
) -> BatchRun:
    """Run every take of ``jobs`` (up-to-date ones skipped unless ``force``) on ``n_jobs``
    processes here, or on the Dask cluster at ``cluster``; write the summary; Ctrl-C
    stops the takes still running (their outputs are not kept) and writes the summary of
    the others."""
    extra_inputs = list(extra_inputs)
    out_dir.mkdir(parents=True, exist_ok=True)
    check_batch(jobs, out_dir, extra_inputs)
    results: dict[str, TakeResult] = {}
    todo = []
    for job in jobs:
        if not force and up_to_date(job, extra_inputs):
            results[job.take.name] = TakeResult(
                job.take.name, str(job.take.source), "up to date", outputs=[str(p) for p in job.outputs]
            )
        else:
            todo.append(job)
    # The dearest takes first, so that the last ones to finish are short (a long take
    # started last would leave the other workers idle).
    todo.sort(key=_cost, reverse=True)
    cancelled = False
    if todo:
        with _Progress(len(jobs), len(jobs) - len(todo), progress) as bars:
            if cluster:
                cancelled = _on_cluster(todo, cluster, results, bars)
            else:
                cancelled = _on_pool(todo, n_jobs or default_jobs(), results, bars)
    ordered = [results[job.take.name] for job in jobs if job.take.name in results]
    for job in jobs:  # never started (Ctrl-C)
        if job.take.name not in results:
            ordered.append(
                TakeResult(job.take.name, str(job.take.source), "cancelled", message="not started")
            )
    run = BatchRun(ordered, cancelled)
    run.summary = write_summary(out_dir, ordered)
    return run


def _gather(futures: dict, results, bars, drain, stop) -> bool:
    """Wait for the takes, showing their progress; on Ctrl-C ``stop`` them and keep
    waiting for those running (they stop within POLL_S). True when stopped."""
    import concurrent.futures as cf

    stopping = False
    pending = set(futures)
    while pending:
        try:
            done, pending = cf.wait(pending, timeout=POLL_S, return_when=cf.FIRST_COMPLETED)
            for take, count, total in drain():
                bars.frames(take, count, total)
            for future in done:
                job = futures[future]
                try:
                    result = future.result()
                except cf.CancelledError:
                    continue
                except Exception as exc:  # the worker itself died (killed, out of memory)
                    result = TakeResult(
                        job.take.name, str(job.take.source), "failed", message=f"worker lost: {exc}"
                    )
                results[job.take.name] = result
                bars.finished(result)
        except KeyboardInterrupt:
            if stopping:
                continue  # already stopping: wait for the running takes to come back
            stopping = True
            stop()
            for future in pending:
                future.cancel()
    return stopping


def _on_pool(jobs, n_jobs, results, bars) -> bool:
    import concurrent.futures as cf
    import multiprocessing

    context = multiprocessing.get_context("spawn")  # no inherited threads or locks
    queue, stop = context.Queue(), context.Event()
    with cf.ProcessPoolExecutor(
        max_workers=min(n_jobs, len(jobs)),
        mp_context=context,
        initializer=_init_pool_worker,
        initargs=(queue, stop),
    ) as pool:
        futures = {pool.submit(run_take, job): job for job in jobs}

        def drain():
            items = []
            while True:
                try:
                    items.append(queue.get_nowait())
                except Exception:  # queue.Empty
                    return items

        return _gather(futures, results, bars, drain, stop.set)


def _on_cluster(jobs, address, results, bars) -> bool:
    try:
        from distributed import Client, Event, Queue
    except ImportError:
        raise BatchError("--cluster needs Dask's distributed (pip install 'liptrack[cluster]')") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise BatchError(f"--cluster {address}: no Dask scheduler answers there ({exc})") from None
    name = f"liptrack-{uuid.uuid4().hex}"
    channel = ClusterChannel(name)
    queue, stop = Queue(name, client=client), Event(name, client=client)
    try:
        executor = client.get_executor(pure=False)  # a concurrent.futures.Executor
        # Dearest first, as on the pool: the scheduler's priorities keep the order.
        futures = {
            executor.submit(run_take, job, channel, priority=len(jobs) - k): job for k, job in enumerate(jobs)
        }

        def drain():
            try:
                return list(queue.get(batch=True))
            except Exception:
                return []

        return _gather(futures, results, bars, drain, stop.set)
    finally:
        client.close()


class _Progress:
    """The batch's bar (takes) and one bar per take running (frames), on stderr."""

    def __init__(self, total: int, skipped: int, enabled: bool):
        self.enabled, self.bars, self.free = enabled, {}, []
        self.overall = None
        if enabled:
            from tqdm import tqdm

            self._tqdm = tqdm
            self.overall = tqdm(total=total, initial=skipped, file=sys.stderr, unit="take", desc="takes")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for bar in self.bars.values():
            bar.close()
        if self.overall is not None:
            self.overall.close()

    def frames(self, take, done, total):
        if not self.enabled:
            return
        bar = self.bars.get(take)
        if bar is None:
            position = self.free.pop(0) if self.free else len(self.bars) + 1
            bar = self._tqdm(
                total=total, file=sys.stderr, unit="frame", desc=take[:24], position=position, leave=False
            )
            bar.position_ = position
            self.bars[take] = bar
        bar.update(done - bar.n)

    def finished(self, result: TakeResult):
        if not self.enabled:
            return
        bar = self.bars.pop(result.take, None)
        if bar is not None:
            self.free.append(bar.position_)
            bar.close()
        self.overall.update(1)
        self.overall.write(
            f"{result.take}: {result.status} ({result.frames} frames, {result.seconds:.1f} s)"
            + (f": {result.message}" if result.message else ""),
            file=sys.stderr,
        )


COLUMNS = ("take", "status", "frames", "lost", "corrected", "seconds", "message")


def summary_table(results: list[TakeResult]) -> str:
    """The summary as an aligned text table."""
    rows = [COLUMNS] + [tuple(str(getattr(r, c)) for c in COLUMNS) for r in results]
    widths = [max(len(row[k]) for row in rows) for k in range(len(COLUMNS) - 1)]
    lines = [
        "  ".join(cell.ljust(w) for cell, w in zip(row[:-1], widths, strict=True)) + "  " + row[-1]
        for row in rows
    ]
    counts = {s: sum(r.status == s for r in results) for s in STATUSES}
    lines.append(", ".join(f"{n} {s}" for s, n in counts.items() if n) + f" of {len(results)} takes")
    return "\n".join(line.rstrip() for line in lines)


def write_summary(out_dir: Path, results: list[TakeResult]) -> list[Path]:
    """liptrack-batch.json and .csv in ``out_dir`` (each written whole)."""
    paths = [out_dir / f"{SUMMARY}.json", out_dir / f"{SUMMARY}.csv"]
    with atomic_path(paths[0]) as tmp:
        document = {"format": "liptrack.batch/1", "takes": [asdict(r) for r in results]}
        Path(tmp).write_text(json.dumps(document, indent=1) + "\n", encoding="utf-8")
    text = io.StringIO()
    writer = csv.writer(text)
    writer.writerow(COLUMNS)
    for r in results:
        writer.writerow([getattr(r, c) for c in COLUMNS])
    with atomic_path(paths[1]) as tmp:
        Path(tmp).write_text(text.getvalue(), encoding="utf-8")
    return paths

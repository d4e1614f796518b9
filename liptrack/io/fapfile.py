"""MPEG-4 ASCII FAP files, version 2.1 (ISO/IEC 14496-2; the layout is in the README).

    2.1 <name> <fps> <nframes>
    <68 tokens 0|1: the mask of FAPs 1..68>                      } two lines
    <frame number> <one integer per masked FAP, ascending order>   } per frame
    ...

Written exactly so: a one-token name, a 68-token mask before every frame (an
unmasked FAP reads as neutral in that frame, so every animated FAP is masked in
every frame), 0-based consecutive frame numbers, integers only, no comments,
FAPs 1 and 2 (viseme, expression records) never masked. Read leniently where
other tools differ (trailing spaces, blank lines, ``#`` comment lines), strictly
where a reader would go wrong, with the line number in every error.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..errors import LiptrackError
from ..model.faps import FAP_NUMBERS

VERSION = "2.1"
FAP_COUNT = 68
#: FAPs 1 and 2 are multi-integer records in some readers: never written.
UNPORTABLE = (1, 2)
#: Refuse to read absurd files instead of allocating for them.
MAX_FRAMES = 10_000_000


class FapFileError(LiptrackError):
    """A .fap file that cannot be read or written; the message names the file and line."""


@dataclass
class FapStream:
    """FAP values per frame: ``values[f, k - 1]`` is FAP k in frame f (integers, FAPU)."""

    name: str
    fps: float
    mask: np.ndarray  # bool (68,): FAPs masked in any frame
    values: np.ndarray  # int32 (frames, 68); unmasked FAPs are 0 (neutral)

    @property
    def frame_count(self) -> int:
        return int(self.values.shape[0])

    @property
    def faps(self) -> list[int]:
        """The masked FAP numbers, ascending."""
        return [int(k) + 1 for k in np.flatnonzero(self.mask)]


def fap_name(name: str) -> str:
    """A name usable as the header's single token (spaces and odd characters become _)."""
    token = re.sub(r"[^A-Za-z0-9_.-]+", "_", name.strip()) or "liptrack"
    return token


def write_fap(path: str | os.PathLike, stream: FapStream) -> None:
    """Write ``stream`` atomically as an ASCII FAP 2.1 file."""
    text = fap_text(stream, str(path))
    with atomic_path(path) as tmp, open(tmp, "w", encoding="ascii", newline="\n") as out:
        out.write(text)


def fap_text(stream: FapStream, where: str = "FAP stream") -> str:
    """``stream`` as the text of an ASCII FAP 2.1 file (``where`` names it in errors)."""
    path = where
    values = np.asarray(stream.values)
    if values.ndim != 2 or values.shape[1] != FAP_COUNT:
        raise FapFileError(f"{path}: FAP values must be (frames, {FAP_COUNT}), got {values.shape}")
    mask = np.asarray(stream.mask, bool).copy()
    for k in UNPORTABLE:
        mask[k - 1] = False
    if not np.isfinite(values).all():
        raise FapFileError(f"{path}: FAP values must be finite")
    ints = np.rint(values).astype(np.int64)
    columns = np.flatnonzero(mask)
    mask_line = " ".join("1" if m else "0" for m in mask)
    lines = [f"{VERSION} {fap_name(stream.name)} {stream.fps:g} {len(ints)}"]
    for f, row in enumerate(ints):
        lines.append(mask_line)
        lines.append(" ".join([str(f), *map(str, row[columns].tolist())]))
    return "\n".join(lines) + "\n"


def _tokens_lines(path: Path):
    """(line number, tokens) of the lines that carry data: blank and # lines skipped."""
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except FileNotFoundError:
        raise FapFileError(f"{path}: no such file") from None
    except OSError as exc:
        raise FapFileError(f"{path}: cannot be read ({exc.strerror})") from None
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise FapFileError(f"{path}:{line}: not a text FAP file (byte {raw[exc.start]:#04x})") from None
    for number, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        if stripped and not stripped.startswith("#"):
            yield number, stripped.split()


def _int(token: str, path: Path, line: int, what: str) -> int:
    if not re.fullmatch(r"[+-]?\d{1,10}", token):
        if re.fullmatch(r"[+-]?\d+", token):
            raise FapFileError(f"{path}:{line}: {what} {token} is out of range")
        raise FapFileError(f"{path}:{line}: {what} must be an integer, got {token!r}")
    value = int(token)
    if abs(value) > 2**31 - 1:
        raise FapFileError(f"{path}:{line}: {what} {token} is out of range")
    return value


def read_fap(path: str | os.PathLike) -> FapStream:
    """Read an ASCII FAP file (2.0 or 2.1). Raises FapFileError with the line number."""
    path = Path(path)
    lines = _tokens_lines(path)
    try:
        line, header = next(lines)
    except StopIteration:
        raise FapFileError(f"{path}: empty file, expected the header '2.1 name fps frames'") from None
    if len(header) != 4:
        raise FapFileError(
            f"{path}:{line}: the header needs 4 tokens (version name fps frames), got {len(header)}"
        )
    version, name, fps_text, count_text = header
    if version not in ("2.0", "2.1"):
        raise FapFileError(f"{path}:{line}: unknown FAP file version {version!r} (expected 2.1)")
    try:
        fps = float(fps_text)
    except ValueError:
        raise FapFileError(f"{path}:{line}: frame rate must be a number, got {fps_text!r}") from None
    if not (0 < fps < 10000):
        raise FapFileError(f"{path}:{line}: frame rate {fps_text} is out of range")
    count = _int(count_text, path, line, "the frame count")
    if not 0 <= count <= MAX_FRAMES:
        raise FapFileError(f"{path}:{line}: frame count {count} is out of range")
    values = np.zeros((count, FAP_COUNT), np.int32)
    seen = np.zeros(FAP_COUNT, bool)
    frame_count = 0
    for line, mask_tokens in lines:
        if frame_count >= count:
            raise FapFileError(f"{path}:{line}: more frames than the header's {count}")
        if len(mask_tokens) != FAP_COUNT:
            raise FapFileError(
                f"{path}:{line}: frame {frame_count}'s mask needs {FAP_COUNT} tokens, got {len(mask_tokens)}"
            )
        if any(t not in ("0", "1") for t in mask_tokens):
            raise FapFileError(f"{path}:{line}: mask tokens must be 0 or 1")
        mask = np.array([t == "1" for t in mask_tokens])
        columns = np.flatnonzero(mask)
        try:
            line, tokens = next(lines)
        except StopIteration:
            raise FapFileError(
                f"{path}: the file ends after frame {frame_count}'s mask, before its values"
            ) from None
        frame = _int(tokens[0], path, line, "the frame number")
        if frame != frame_count:
            raise FapFileError(f"{path}:{line}: frame number {frame} out of order (expected {frame_count})")
        if len(tokens) - 1 != len(columns):
            raise FapFileError(
                f"{path}:{line}: frame {frame} has {len(tokens) - 1} values, its mask asks for {len(columns)}"
            )
        row = [_int(t, path, line, f"FAP {k + 1}") for t, k in zip(tokens[1:], columns, strict=True)]
        values[frame, columns] = row
        seen |= mask
        frame_count += 1
    if frame_count != count:
        raise FapFileError(f"{path}: the header says {count} frames, the file has {frame_count}")
    mask = seen
    return FapStream(name=name, fps=fps, mask=mask, values=values)


def fap_stream(document: dict, name: str | None = None) -> FapStream:
    """A track document's filtered FAPs (faps.add_faps) as a .fap stream (every frame,
    supported FAPs masked)."""
    values = np.zeros((len(document["frames"]), FAP_COUNT), np.int32)
    for i, frame in enumerate(document["frames"]):
        for key, v in frame.get("faps", {}).items():
            values[i, int(key) - 1] = v
    mask = np.zeros(FAP_COUNT, bool)
    mask[[n - 1 for n in document.get("faps_supported", FAP_NUMBERS)]] = True
    return FapStream(
        name=name or document.get("source", "liptrack"),
        fps=float(document.get("fps") or 25.0),
        mask=mask,
        values=values,
    )

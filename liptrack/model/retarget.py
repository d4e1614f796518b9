"""FAPs to shape-key weights, through mapping tables (data files in rigs/).

A table maps FAPs to the shape keys of one naming scheme. Each channel is

    weight = clip(gain * sum_k(coefficient_k * FAP_k) + offset, min, max)

so one mechanism serves the default rig (a key per FAP direction: coefficient
1/R or -1/R, clipped at 0) and other schemes such as ARKit-style mouth shapes
(``jawOpen``, ``mouthSmileLeft`` ...), and users tune ``gain`` and ``offset`` per
channel to drive rigs they already have.

Table file (JSON)::

    {"format": "liptrack.mapping/1", "name": "ARKit", "channels": {
        "jawOpen": {"faps": {"3": 0.00125}, "gain": 1.0, "offset": 0.0, "min": 0.0, "max": 1.0}, ...}}
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..atomic import atomic_path, read_json
from ..errors import LiptrackError
from .rig import RIGS

#: A mapping table is a few kilobytes: one this large is no table (``/dev/zero`` is refused
#: as no regular file before that).
MAX_MAPPING_BYTES = 16 << 20

FORMAT = "liptrack.mapping/1"
#: The tables that ship with liptrack, by name (``--mapping NAME``).
BUILTIN = {"default": RIGS / "default_head.map.json", "arkit": RIGS / "arkit.map.json"}


#: Weights smaller than this are written as exactly 0.
ZERO_WEIGHT = 1e-9


class MappingError(LiptrackError):
    """A mapping table that cannot be used; the message names the file and the channel."""


@dataclass
class Channel:
    faps: dict[int, float]  # FAP number -> coefficient (weight per FAPU)
    gain: float = 1.0
    offset: float = 0.0
    min: float = 0.0
    max: float = float("inf")

    def to_json(self) -> dict:
        out = {
            "faps": {str(k): v for k, v in self.faps.items()},
            "gain": self.gain,
            "offset": self.offset,
            "min": self.min,
        }
        if np.isfinite(self.max):
            out["max"] = self.max
        return out


@dataclass
class Mapping:
    name: str
    channels: dict[str, Channel] = field(default_factory=dict)
    source: Path | None = None  # the file it was read from (an input no output may replace)

    @property
    def names(self) -> list[str]:
        return list(self.channels)

    def matrix(self, fap_numbers) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(coefficients (C, len(fap_numbers)), gain, offset, lo, hi) for vectorised use."""
        col = {n: i for i, n in enumerate(fap_numbers)}
        coef = np.zeros((len(self.channels), len(col)))
        for r, ch in enumerate(self.channels.values()):
            for k, v in ch.faps.items():
                if k in col:
                    coef[r, col[k]] = v
        chans = list(self.channels.values())
        return (
            coef,
            np.array([c.gain for c in chans]),
            np.array([c.offset for c in chans]),
            np.array([c.min for c in chans]),
            np.array([c.max for c in chans]),
        )

    def apply(self, faps: np.ndarray, fap_numbers) -> np.ndarray:
        """Weights (F, channels) of FAP values (F, len(fap_numbers))."""
        coef, gain, offset, lo, hi = self.matrix(list(fap_numbers))
        weights = np.clip(gain * (np.asarray(faps, float) @ coef.T) + offset, lo, hi)
        # A key the FAPs leave at rest is exactly 0, not the last bits of a sum of products
        # that differ between machines' BLAS (6.9e-18).
        weights[np.abs(weights) < ZERO_WEIGHT] = 0.0
        return weights

    def weights(self, faps: dict[int, float]) -> dict[str, float]:
        numbers = sorted(faps)
        values = self.apply(np.array([[faps[n] for n in numbers]]), numbers)[0]
        return dict(zip(self.names, values.tolist(), strict=True))

    def with_gain(self, gains: dict[str, float]) -> Mapping:
        """A copy with the named channels' gains replaced."""
        unknown = set(gains) - set(self.channels)
        if unknown:
            raise MappingError(f"mapping {self.name!r} has no channels named {sorted(unknown)}")
        channels = {
            n: Channel(dict(c.faps), gains.get(n, c.gain), c.offset, c.min, c.max)
            for n, c in self.channels.items()
        }
        return Mapping(self.name, channels, self.source)

    def to_json(self) -> dict:
        return {
            "format": FORMAT,
            "name": self.name,
            "channels": {n: c.to_json() for n, c in self.channels.items()},
        }


def parse_gains(items) -> dict[str, float]:
    """Per-channel gains from texts ``CHANNEL=GAIN`` (a list, or one comma-separated text)."""
    if isinstance(items, str):
        items = items.split(",")
    gains = {}
    for item in filter(None, (i.strip() for i in items or [])):
        name, _, value = item.partition("=")
        try:
            gains[name.strip()] = float(value)
        except ValueError:
            raise MappingError(f"gain {item!r}: expected CHANNEL=NUMBER, e.g. jawOpen=1.2") from None
        if not math.isfinite(gains[name.strip()]):
            raise MappingError(f"gain {item!r}: the gain must be a finite number")
    return gains


def write_mapping(path: str | os.PathLike, mapping: Mapping) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as f:
        json.dump(mapping.to_json(), f, indent=1)
        f.write("\n")


def load_mapping(source: str | os.PathLike = "default") -> Mapping:
    """A table by built-in name (``default``, ``arkit``) or from a JSON file."""
    path = BUILTIN.get(str(source), Path(source))
    if not Path(path).exists():
        known = ", ".join(BUILTIN)
        raise MappingError(f"{path}: no such mapping table (built-in tables: {known})")
    doc = read_json(path, "mapping table", MappingError, limit=MAX_MAPPING_BYTES)
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or not isinstance(doc.get("channels"), dict):
        raise MappingError(f"{path}: not a {FORMAT} table")
    channels = {}
    for name, ch in doc["channels"].items():
        try:
            faps = {int(k): float(v) for k, v in ch["faps"].items()}
            channels[name] = Channel(
                faps,
                float(ch.get("gain", 1.0)),
                float(ch.get("offset", 0.0)),
                float(ch.get("min", 0.0)),
                float(ch.get("max", float("inf"))),
            )
            c = channels[name]
            if not all(math.isfinite(v) for v in (*faps.values(), c.gain, c.offset, c.min)) or math.isnan(
                c.max
            ):
                raise ValueError("its coefficients, gain, offset and min must be finite numbers")
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise MappingError(f"{path}: channel {name!r} is malformed ({exc})") from None
    return Mapping(str(doc.get("name", Path(path).stem)), channels, Path(path))


def mapping_source(mapping: Mapping | str | os.PathLike | None) -> Path | None:
    """The file a mapping table comes from (a table, a built-in name or a path), if any."""
    if isinstance(mapping, Mapping):
        return mapping.source
    if mapping is None:
        return None
    path = BUILTIN.get(str(mapping), Path(mapping))
    return Path(path) if Path(path).is_file() else None


def default_rig_mapping(references: dict[str, float]) -> Mapping:
    """The default rig's table: one channel per key, weight = FAP / R on the key's side.

    Where the rig's keys overlap, what another key already moves is taken off, so a
    FAP stream in which a displacement shows in several FAPs (the tracker's) moves
    each feature point once:

    * open_jaw carries the lower lip: the lower-lip keys get FAP 5 + FAP 3 and
      FAP 52 + FAP 3 (both are negative by about FAP 3 when the jaw opens);
    * an outer corner key carries the inner corner: the inner corner keys get
      FAP 6 - FAP 53, FAP 7 - FAP 54, FAP 12 - FAP 59, FAP 13 - FAP 60.
    """
    carried = {5: {3: 1.0}, 52: {3: 1.0}, 6: {53: -1.0}, 7: {54: -1.0}, 12: {59: -1.0}, 13: {60: -1.0}}
    channels = {}
    for key, ref in references.items():
        fap = int(key[3:5])
        coefficients = {fap: 1.0, **carried.get(fap, {})}
        # Weight 1 is the key's full reference motion (half an MNS or MW, a whole MNS for
        # the jaw): beyond it the generated shapes would only grow grotesque.
        channels[key] = Channel({k: v / ref for k, v in coefficients.items()}, max=1.0)
    return Mapping("default", channels)

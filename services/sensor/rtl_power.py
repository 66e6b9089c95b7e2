"""`rtl_power` CSV lines -> channel power, no I/O.

Entry: `parse_line(line)` -> `Hop`, `band_powers_db(hop, bands)`; dB relative to full scale, not dBm.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime

import numpy as np
import numpy.typing as npt

from rssiloc.services.sensor.bands import Band, bin_weights

MAX_BINS = 1 << 20  # rtl_power's -f step gives at most 2^20 bins per hop (it refuses more)
MAX_LINE = MAX_BINS * 10  # bytes: "-123.45, " per bin; a longer line is not rtl_power's
COVERED = 1.0 - 1e-9  # a band is inside the hop when all of its width is


class CsvError(ValueError):
    """A line that is not rtl_power's format; the message says which part."""


@dataclass(frozen=True)
class Hop:
    """One rtl_power line: `stamp` (naive local datetime), edges and bin width in Hz, FFTs averaged, (B,) values."""

    stamp: datetime
    low_hz: float
    high_hz: float
    step_hz: float
    samples: int
    values: npt.NDArray[np.float64]


def parse_line(line: str, linear: bool = False) -> Hop:
    """One CSV line -> Hop (CsvError otherwise). `linear`: the values are linear power (rtl_power -L)."""
    parts = line.strip().split(",")
    if len(parts) < 7:
        raise CsvError(f"{len(parts)} fields, expected date, time, Hz low, Hz high, Hz step, samples, values...")
    try:
        stamp = datetime.strptime(f"{parts[0].strip()} {parts[1].strip()}", "%Y-%m-%d %H:%M:%S")
    except ValueError:
        raise CsvError(f"bad date/time {parts[0].strip()!r}, {parts[1].strip()!r}") from None
    try:
        low, high, step = float(parts[2]), float(parts[3]), float(parts[4])
        samples = int(parts[5])
        values = np.array(parts[6:], dtype=np.float64)
    except ValueError:
        raise CsvError("a number field is not a number") from None
    if not all(math.isfinite(v) for v in (low, high, step)) or not 0 <= low < high or step <= 0:
        raise CsvError(f"bad hop edges {low:g}..{high:g} step {step:g}")
    if samples < 0 or values.size > MAX_BINS:
        raise CsvError(f"bad samples {samples} or {values.size} bins")
    if linear:
        with np.errstate(divide="ignore", invalid="ignore"):
            values = 10.0 * np.log10(values)
    return Hop(stamp, low, high, step, samples, values)


def band_powers_db(hop: Hop, bands: list[Band]) -> list[tuple[int, float]]:
    """(channel, band power in dB) for each band fully inside the hop whose bins are all finite."""
    inside = [b for b in bands if b.low_hz >= hop.low_hz and b.high_hz <= hop.high_hz]
    if not inside:
        return []
    edges = np.linspace(hop.low_hz, hop.high_hz, hop.values.size + 1)
    w = bin_weights(edges, inside)
    out: list[tuple[int, float]] = []
    lin = np.power(10.0, hop.values / 10.0)
    for band, row in zip(inside, w, strict=True):
        used = row > 0
        if row.sum() * (edges[1] - edges[0]) < band.width_hz * COVERED or not np.all(np.isfinite(lin[used])):
            continue
        p = float(row[used] @ lin[used])
        if p > 0 and math.isfinite(p):
            out.append((band.channel, 10.0 * math.log10(p)))
    return out

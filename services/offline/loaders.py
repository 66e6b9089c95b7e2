"""Offline inputs -> RssiSamples (and any recorded Calibrations), one loader per file kind.

CSV: `time_s,lat,lon,alt_m,channel,rssi_dbm` (header required; extra columns ignored; `channel` optional, default 0;
alt_m above home; optional `roll_deg,pitch_deg,yaw_deg`, the aircraft's attitude for the antenna model: a row with
an unusable attitude keeps its reading, without attitude, and is counted as `bad_attitude`). UTF-8, with or without
a byte-order mark. MCAP: written by rssiloc's recorder (JSON messages on rssiloc/{vehicle}/rssi/{channel} and
.../calibration/{channel}). tlog: MAVLink telemetry with RSSI_SCAN, decoded by ingest's own reader and decoder, so a
tlog gives exactly the samples the live ingest would publish from it (positions of position-less scans
interpolated from GLOBAL_POSITION_INT, glitches rejected and counted by the same rules).
Bad rows are skipped and counted by reason, never raised: one bad row never refuses a file. Samples are held as
columns (`Columns`, numpy arrays), not one object per row: a 10 Hz all-day log has a million rows.
"""

from __future__ import annotations

import array
import csv
import logging
import math
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np
import numpy.typing as npt

from rssiloc.schemas import keys
from rssiloc.schemas.messages import T_NS_MAX, Calibration, RssiSample
from rssiloc.schemas.validation import MessageError
from rssiloc.services.ingest.decoder import Decoder
from rssiloc.services.ingest.reader import MessageReader
from rssiloc.services.ingest.sources import TlogSource
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.recording import read_recording

log = logging.getLogger("rssiloc.estimate")

CSV_VEHICLE = "file"  # a CSV names no vehicle
MAX_ROW_CHARS = 131_072  # csv.field_size_limit()'s default: a longer row is not a reading (skipped as `oversize`)
# A sample this close to a pole is refused (`polar`): the estimator's local frame is centred on the data, and a
# transverse Mercator centred at a pole has no east; no survey flies within 11 km of one.
POLAR_LAT_DEG = 89.9

Array = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class Columns:
    """Samples as columns, in file order. Arrays (N,): vehicle (index into `vehicles`), t_ns int64, channel int64,
    lat, lon degrees, alt_m MSL, rel_alt_m above home, rssi_dbm; attitude_deg (N, 3) roll, pitch, yaw degrees, a
    NaN row where the sample has none."""

    vehicles: tuple[str, ...]
    vehicle: IntArray
    t_ns: IntArray
    channel: IntArray
    lat: Array
    lon: Array
    alt_m: Array
    rel_alt_m: Array
    rssi_dbm: Array
    attitude_deg: Array

    @property
    def n(self) -> int:
        return int(self.t_ns.size)

    @classmethod
    def empty(cls) -> Columns:
        return cls.from_samples([])

    @classmethod
    def from_samples(cls, samples: Sequence[RssiSample]) -> Columns:
        names = tuple(dict.fromkeys(s.vehicle for s in samples))
        index = {v: i for i, v in enumerate(names)}

        def col(get: Callable[[RssiSample], float]) -> Array:
            return np.fromiter((get(s) for s in samples), dtype=float, count=len(samples))

        att = np.full((len(samples), 3), np.nan)
        for i, s in enumerate(samples):
            if s.roll_deg is not None and s.pitch_deg is not None and s.yaw_deg is not None:
                att[i] = (s.roll_deg, s.pitch_deg, s.yaw_deg)
        return cls(names, np.fromiter((index[s.vehicle] for s in samples), dtype=np.int64, count=len(samples)),
                   np.fromiter((s.t_ns for s in samples), dtype=np.int64, count=len(samples)),
                   np.fromiter((s.channel for s in samples), dtype=np.int64, count=len(samples)),
                   col(lambda s: s.lat), col(lambda s: s.lon), col(lambda s: s.alt_m), col(lambda s: s.rel_alt_m),
                   col(lambda s: s.rssi_dbm), att)

    def select(self, mask: npt.NDArray[np.bool_]) -> Columns:
        return Columns(self.vehicles, self.vehicle[mask], self.t_ns[mask], self.channel[mask], self.lat[mask],
                       self.lon[mask], self.alt_m[mask], self.rel_alt_m[mask], self.rssi_dbm[mask],
                       self.attitude_deg[mask])

    def samples(self) -> list[RssiSample]:
        """One RssiSample per row (for callers that want messages; the estimate itself works on the columns)."""
        out = []
        for i in range(self.n):
            r, p, y = (None if not math.isfinite(v) else float(v) for v in self.attitude_deg[i])
            if r is None or p is None or y is None:
                r = p = y = None
            out.append(RssiSample(int(self.t_ns[i]), self.vehicles[self.vehicle[i]], int(self.channel[i]),
                                  float(self.lat[i]), float(self.lon[i]), float(self.alt_m[i]),
                                  float(self.rel_alt_m[i]), float(self.rssi_dbm[i]), r, p, y))
        return out


@dataclass
class Loaded:
    """A file's samples (columns), recorded calibrations and the count of rows skipped, by reason."""

    columns: Columns = field(default_factory=Columns.empty)
    calibrations: list[Calibration] = field(default_factory=list)
    rejected: Counter[str] = field(default_factory=Counter)
    _samples: list[RssiSample] | None = None

    @property
    def samples(self) -> list[RssiSample]:
        if self._samples is None:
            self._samples = self.columns.samples()
        return self._samples


def load_csv(path: Path) -> Loaded:
    """A CSV as columns; every row that cannot be a reading is skipped and counted (see the module docstring)."""
    out = Loaded()
    with open(path, newline="", encoding="utf-8-sig", errors="replace") as fh:
        lines = _bounded_lines(fh, out.rejected)
        # one line is one row: a stray quote must not swallow the lines after it (quotes are stripped per field)
        reader = csv.reader(lines, quoting=csv.QUOTE_NONE)
        try:
            header = [h.strip().strip('"') for h in next(reader)]
        except StopIteration:
            raise ValueError(f"{path}: empty CSV (no header)") from None
        need = ("time_s", "lat", "lon", "alt_m", "rssi_dbm")
        missing = [c for c in need if c not in header]
        if missing:
            raise ValueError(f"{path}: CSV header lacks {', '.join(sorted(missing))} "
                             f"(need time_s,lat,lon,alt_m,channel,rssi_dbm)")
        idx = [header.index(c) for c in need]
        ch_i = header.index("channel") if "channel" in header else None
        att_i = [header.index(c) for c in ATTITUDE_COLUMNS] if all(c in header for c in ATTITUDE_COLUMNS) else None
        out.columns = _parse_rows(reader, idx, ch_i, att_i, out.rejected)
    return out


def _bounded_lines(fh: IO[str], rejected: Counter[str]) -> Iterator[str]:
    """The file's lines, each read at most MAX_ROW_CHARS at a time: a longer line is skipped (counted `oversize`)
    without ever holding it whole."""
    while True:
        line = fh.readline(MAX_ROW_CHARS + 1)
        if not line:
            return
        if len(line) > MAX_ROW_CHARS:
            rejected["oversize"] += 1
            while line and not line.endswith("\n"):  # the rest of this line, a chunk at a time
                line = fh.readline(MAX_ROW_CHARS)
            continue
        yield line


def _parse_rows(reader: Iterator[list[str]], idx: list[int], ch_i: int | None, att_i: list[int] | None,
                rejected: Counter[str]) -> Columns:
    t_col, lat_col, lon_col, alt_col, rssi_col = (array.array("d") for _ in range(5))
    ch_col = array.array("q")
    att_col = array.array("d")
    fl = float
    while True:
        try:
            row = next(reader)
        except StopIteration:
            break
        except csv.Error:
            rejected["unparsable"] += 1
            continue
        if not row:
            continue  # a blank line (as csv.DictReader skips it)
        if len(row) <= max(idx):
            rejected["unparsable"] += 1
            continue
        try:
            t, lat, lon, alt, rssi = (fl(row[i].strip('" ')) for i in idx)
            ch_text = row[ch_i].strip('" ') if ch_i is not None and ch_i < len(row) else ""
            ch = int(fl(ch_text)) if ch_text else 0
        except (ValueError, OverflowError):
            rejected["unparsable"] += 1
            continue
        reason = _row_problem(t, lat, lon, alt, rssi, ch)
        if reason is not None:
            rejected[reason] += 1
            continue
        t_col.append(t)
        lat_col.append(lat)
        lon_col.append(lon)
        alt_col.append(alt)
        rssi_col.append(rssi)
        ch_col.append(ch)
        if att_i is not None:
            att_col.extend(_csv_attitude([row[i] if i < len(row) else "" for i in att_i], rejected))
    n = len(t_col)
    t_s = np.frombuffer(t_col, dtype=float) if n else np.zeros(0)
    alt_m = np.frombuffer(alt_col, dtype=float).copy() if n else np.zeros(0)
    att = (np.frombuffer(att_col, dtype=float).reshape(n, 3).copy() if att_i is not None and n
           else np.full((n, 3), np.nan))
    return Columns((CSV_VEHICLE,), np.zeros(n, dtype=np.int64), np.round(t_s * 1e9).astype(np.int64),
                   np.frombuffer(ch_col, dtype=np.int64).copy() if n else np.zeros(0, dtype=np.int64),
                   np.frombuffer(lat_col, dtype=float).copy() if n else np.zeros(0),
                   np.frombuffer(lon_col, dtype=float).copy() if n else np.zeros(0),
                   alt_m, alt_m.copy(), np.frombuffer(rssi_col, dtype=float).copy() if n else np.zeros(0), att)


T_S_MAX = T_NS_MAX / 1e9  # the schemas' bound on t_ns (2100-01-01)


def _row_problem(t: float, lat: float, lon: float, alt: float, rssi: float, ch: int) -> str | None:
    """Why a parsed row cannot be a reading (the reason it is counted under), or None."""
    if not (math.isfinite(t) and math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)
            and math.isfinite(rssi)):
        return "not_finite"
    if lat == 0.0 and lon == 0.0:
        return "null_island"  # a GPS without a fix reports 0/0
    if not (0 <= t <= T_S_MAX and -90 <= lat <= 90 and -180 <= lon <= 180 and -1000 <= alt <= 20000
            and -200 <= rssi <= 50 and 0 <= ch <= 255):
        return "out_of_range"
    if abs(lat) > POLAR_LAT_DEG:
        return "polar"
    return None


ATTITUDE_COLUMNS = ("roll_deg", "pitch_deg", "yaw_deg")
ATTITUDE_LIMITS = ((-180.0, 180.0), (-90.0, 90.0), (-180.0, 360.0))  # as RssiSample's schema
NO_ATTITUDE = (math.nan, math.nan, math.nan)


def _csv_attitude(texts: list[str], rejected: Counter[str]) -> tuple[float, float, float]:
    """roll, pitch, yaw degrees of a row, or NaNs: none given, or unusable (counted `bad_attitude`)."""
    texts = [t.strip('" ') for t in texts]
    if not any(texts):
        return NO_ATTITUDE
    try:
        vals = [float(v) for v in texts]
    except ValueError:
        vals = []
    ok = len(vals) == 3 and all(math.isfinite(v) and lo <= v <= hi
                                for v, (lo, hi) in zip(vals, ATTITUDE_LIMITS, strict=True))
    if not ok:
        rejected["bad_attitude"] += 1  # the reading stays; only the antenna model loses this row's attitude
        return NO_ATTITUDE
    return vals[0], vals[1], vals[2]


def load_mcap(path: Path) -> Loaded:
    out = Loaded()
    samples: list[RssiSample] = []
    for rec in read_recording(path, [keys.rssi_all(), keys.calibration_all()]):
        try:
            msg = rec.message()
        except MessageError:
            out.rejected["bad_message"] += 1
            continue
        if isinstance(msg, RssiSample):
            samples.append(msg)
        elif isinstance(msg, Calibration):
            out.calibrations.append(msg)
    out.columns = Columns.from_samples(samples)
    return out


def load_tlog(path: Path) -> Loaded:
    out = Loaded()
    counters = Counters(log)
    source = TlogSource(str(path), "asfast", lambda detail: counters.reject("garbage", detail))
    reader, decoder = MessageReader(counters), Decoder(counters)
    samples: list[RssiSample] = []

    def take(outputs: Sequence[tuple[str, object]]) -> None:
        samples.extend(msg for _key, msg in outputs if isinstance(msg, RssiSample))

    while (chunks := source.read(0.0)) is not None:
        for chunk in chunks:
            for msg in reader.unit(chunk):
                take(decoder.on_message(msg))
    take(decoder.finish())
    out.columns = Columns.from_samples(samples)
    out.rejected.update({k.removeprefix("rejected_"): v for k, v in counters.snapshot().items()
                         if k.startswith("rejected_")})
    return out


LOADERS: dict[str, Callable[[Path], Loaded]] = {".csv": load_csv, ".mcap": load_mcap, ".tlog": load_tlog}


def load(path: Path) -> Loaded:
    """Any supported file; samples too near a pole for the estimator's frame are skipped (`polar`) whatever the
    file kind (a recording's samples passed the schema, which allows +-90)."""
    loader = LOADERS.get(path.suffix.lower())
    if loader is None:
        raise ValueError(f"{path}: unsupported input (known: {', '.join(sorted(LOADERS))})")
    loaded = loader(path)
    polar = np.abs(loaded.columns.lat) > POLAR_LAT_DEG
    if polar.any():
        loaded.rejected["polar"] += int(polar.sum())
        loaded.columns = loaded.columns.select(~polar)
        loaded._samples = None
    return loaded

"""Offline inputs -> RssiSamples (and any recorded Calibrations), one loader per file kind.

CSV: `time_s,lat,lon,alt_m,channel,rssi_dbm` (header required; extra columns ignored; `channel` optional, default 0;
alt_m above home; optional `roll_deg,pitch_deg,yaw_deg`, the aircraft's attitude for the antenna model: a row with
an unusable attitude keeps its reading, without attitude, and is counted as `bad_attitude`). MCAP: written by
rssiloc's recorder (JSON messages on rssiloc/{vehicle}/rssi/{channel} and .../calibration/{channel}). tlog: MAVLink
telemetry with RSSI_SCAN, decoded by ingest's own reader and decoder, so a tlog gives exactly the samples the live
ingest would publish from it (positions of position-less scans interpolated from GLOBAL_POSITION_INT, glitches
rejected and counted by the same rules).
Bad rows are skipped and counted by reason, never raised.
"""

from __future__ import annotations

import csv
import logging
import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from schemas import keys
from schemas.messages import Calibration, RssiSample
from schemas.validation import MessageError
from services.ingest.decoder import Decoder
from services.ingest.reader import MessageReader
from services.ingest.sources import TlogSource
from services.runtime.counters import Counters
from services.runtime.recording import read_recording

log = logging.getLogger("rssiloc.estimate")

CSV_VEHICLE = "file"  # a CSV names no vehicle


@dataclass
class Loaded:
    samples: list[RssiSample] = field(default_factory=list)
    calibrations: list[Calibration] = field(default_factory=list)
    rejected: Counter[str] = field(default_factory=Counter)


def load_csv(path: Path) -> Loaded:
    out = Loaded()
    with open(path, newline="", encoding="utf-8", errors="replace") as fh:
        reader = csv.DictReader(fh)
        need = {"time_s", "lat", "lon", "alt_m", "rssi_dbm"}
        missing = need - set(reader.fieldnames or [])
        if missing:
            raise ValueError(f"{path}: CSV header lacks {', '.join(sorted(missing))}")
        for row in reader:
            s = _csv_row(row, out.rejected)
            if s is not None:
                out.samples.append(s)
    return out


def _csv_row(row: dict[str, str | None], rejected: Counter[str]) -> RssiSample | None:
    try:
        t = float(row["time_s"] or "nan")
        lat, lon = float(row["lat"] or "nan"), float(row["lon"] or "nan")
        alt = float(row["alt_m"] or "nan")
        rssi = float(row["rssi_dbm"] or "nan")
        ch_text = (row.get("channel") or "0").strip()
        ch = int(float(ch_text))
    except (ValueError, TypeError):
        rejected["unparsable"] += 1
        return None
    if not all(math.isfinite(v) for v in (t, lat, lon, alt, rssi)):
        rejected["not_finite"] += 1
        return None
    if lat == 0.0 and lon == 0.0:
        rejected["null_island"] += 1  # a GPS without a fix reports 0/0
        return None
    if not _in_range(t, lat, lon, alt, rssi, ch):
        rejected["out_of_range"] += 1
        return None
    return RssiSample(int(round(t * 1e9)), CSV_VEHICLE, ch, lat, lon, alt, alt, rssi, *_csv_attitude(row, rejected))


ATTITUDE_COLUMNS = ("roll_deg", "pitch_deg", "yaw_deg")
ATTITUDE_LIMITS = ((-180.0, 180.0), (-90.0, 90.0), (-180.0, 360.0))  # as RssiSample's schema


def _csv_attitude(row: dict[str, str | None], rejected: Counter[str]) -> tuple[float | None, float | None,
                                                                              float | None]:
    texts = [(row.get(c) or "").strip() for c in ATTITUDE_COLUMNS]
    if not any(texts):
        return None, None, None
    try:
        vals = [float(v) for v in texts]
    except ValueError:
        vals = []
    ok = len(vals) == 3 and all(math.isfinite(v) and lo <= v <= hi
                                for v, (lo, hi) in zip(vals, ATTITUDE_LIMITS, strict=True))
    if not ok:
        rejected["bad_attitude"] += 1  # the reading stays; only the antenna model loses this row's attitude
        return None, None, None
    return vals[0], vals[1], vals[2]


def _in_range(t: float, lat: float, lon: float, alt: float, rssi: float, ch: int) -> bool:
    return (0 <= t < 1e11 and -90 <= lat <= 90 and -180 <= lon <= 180 and -1000 <= alt <= 20000 and -200 <= rssi <= 50
            and 0 <= ch <= 255)


def load_mcap(path: Path) -> Loaded:
    out = Loaded()
    for rec in read_recording(path, [keys.rssi_all(), keys.calibration_all()]):
        try:
            msg = rec.message()
        except MessageError:
            out.rejected["bad_message"] += 1
            continue
        if isinstance(msg, RssiSample):
            out.samples.append(msg)
        elif isinstance(msg, Calibration):
            out.calibrations.append(msg)
    return out


def load_tlog(path: Path) -> Loaded:
    out = Loaded()
    counters = Counters(log)
    source = TlogSource(str(path), "asfast", lambda detail: counters.reject("garbage", detail))
    reader, decoder = MessageReader(counters), Decoder(counters)

    def take(outputs: Sequence[tuple[str, object]]) -> None:
        out.samples.extend(msg for _key, msg in outputs if isinstance(msg, RssiSample))

    while (chunks := source.read(0.0)) is not None:
        for chunk in chunks:
            for msg in reader.unit(chunk):
                take(decoder.on_message(msg))
    take(decoder.finish())
    out.rejected.update({k.removeprefix("rejected_"): v for k, v in counters.snapshot().items()
                         if k.startswith("rejected_")})
    return out


LOADERS: dict[str, Callable[[Path], Loaded]] = {".csv": load_csv, ".mcap": load_mcap, ".tlog": load_tlog}


def load(path: Path) -> Loaded:
    loader = LOADERS.get(path.suffix.lower())
    if loader is None:
        raise ValueError(f"{path}: unsupported input (known: {', '.join(sorted(LOADERS))})")
    return loader(path)

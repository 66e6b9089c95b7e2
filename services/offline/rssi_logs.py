"""An RSSI log kept by another device (an SDR logging on its own clock): rtl_power's CSV, channels integrated by
bands as the live sensor does (services/sensor/rtl_power.py), or a CSV with a header naming `time_s` (Unix s) or
`time_utc` (ISO 8601), `rssi_dbm` and optionally `channel`. offline/join.py gives each reading a position.

rtl_power stamps its lines in the host's LOCAL time to the second: `timezone` says which (an IANA name or a UTC
offset such as +02:00; default UTC). What that clock is off by, join.py estimates. Bad lines are counted by reason,
never raised."""

from __future__ import annotations

import csv
import math
from collections import Counter
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta, timezone, tzinfo
from pathlib import Path
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

import numpy as np
import numpy.typing as npt

from rssiloc.services.sensor.bands import Band, check_bands
from rssiloc.services.sensor.rtl_power import MAX_LINE, CsvError, band_powers_db, parse_line

Array = npt.NDArray[np.float64]
MAX_CHANNEL = 255


@dataclass(frozen=True)
class RssiLog:
    """t_s (M,) s on the device's clock (as UTC), channel (M,) int64, rssi_db (M,) dB (dBm, or rtl_power's dB of
    full scale: ml fits P0, so a constant offset does not move the estimate); rejected lines by reason."""

    t_s: Array
    channel: npt.NDArray[np.int64]
    rssi_db: Array
    rejected: Counter[str]
    kind: str


def parse_timezone(text: str) -> tzinfo:
    """'UTC', 'Europe/Istanbul' or '+03:00' -> tzinfo; ValueError with one line otherwise."""
    t = text.strip()
    if t[:1] in "+-" and ":" in t:
        hours, _sep, minutes = t[1:].partition(":")
        if hours.isdigit() and minutes.isdigit() and int(hours) <= 14 and int(minutes) < 60:
            sign = -1 if t[0] == "-" else 1
            return timezone(sign * timedelta(hours=int(hours), minutes=int(minutes)))
    try:
        return ZoneInfo(t)
    except (ZoneInfoNotFoundError, ValueError):
        raise ValueError(f"--timezone {text!r}: not a time zone (an IANA name such as Europe/Istanbul, or +03:00)")\
            from None


def _rtl_power(path: Path, bands: list[Band], tz: tzinfo, linear: bool) -> RssiLog:
    if not bands:
        raise ValueError(f"{path}: an rtl_power log needs --channel CH=CENTER:WIDTH for each band to read")
    check_bands(bands)
    t: list[float] = []
    ch: list[int] = []
    db: list[float] = []
    rejected: Counter[str] = Counter()
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if not line.strip():
                continue
            if len(line) > MAX_LINE:
                rejected["oversize"] += 1
                continue
            try:
                hop = parse_line(line, linear)
            except CsvError:
                rejected["bad_line"] += 1
                continue
            stamp = hop.stamp.replace(tzinfo=tz).timestamp()
            for channel, value in band_powers_db(hop, bands):
                if math.isfinite(value):
                    t.append(stamp)
                    ch.append(channel)
                    db.append(value)
                else:
                    rejected["no_power"] += 1
    if not t and not rejected:
        names = ", ".join(f"{b.channel}={b.center_hz:g}:{b.width_hz:g}" for b in bands)
        raise ValueError(f"{path}: no rtl_power line covers the band of --channel {names} (each band must lie "
                         "inside one hop)")
    return RssiLog(np.array(t), np.array(ch, dtype=np.int64), np.array(db), rejected, "rtl_power CSV")


def _time_of(row: dict[str, str]) -> float:
    if "time_s" in row:
        return float(row["time_s"])
    stamp = datetime.fromisoformat(row["time_utc"].strip().replace("Z", "+00:00"))
    return (stamp if stamp.tzinfo else stamp.replace(tzinfo=UTC)).timestamp()


def _table(path: Path) -> RssiLog:
    t: list[float] = []
    ch: list[int] = []
    db: list[float] = []
    rejected: Counter[str] = Counter()
    with open(path, newline="", encoding="utf-8-sig", errors="replace") as fh:
        reader = csv.DictReader(fh)
        fields = reader.fieldnames or []
        if "rssi_dbm" not in fields or not ({"time_s", "time_utc"} & set(fields)):
            raise ValueError(f"{path}: an RSSI CSV needs a header with time_s (Unix s) or time_utc, and rssi_dbm")
        for row in reader:
            try:
                ts, value = _time_of(row), float(row["rssi_dbm"])
                channel = int(row.get("channel") or 0)
            except (TypeError, ValueError, KeyError):
                rejected["bad_row"] += 1
                continue
            if not (math.isfinite(ts) and math.isfinite(value) and 0 <= channel <= MAX_CHANNEL):
                rejected["bad_row"] += 1
                continue
            t.append(ts)
            ch.append(channel)
            db.append(value)
    return RssiLog(np.array(t), np.array(ch, dtype=np.int64), np.array(db), rejected, "RSSI CSV")


def _first_line(path: Path) -> str:
    with open(path, encoding="utf-8-sig", errors="replace") as fh:
        for line in fh:
            if line.strip():
                return line[:MAX_LINE]
    raise ValueError(f"{path}: empty RSSI log")


def load_rssi_log(path: Path, bands: list[Band], tz: tzinfo = UTC, linear: bool = False) -> RssiLog:
    """rtl_power's CSV (its first line parses as one of its lines) or a headed RSSI CSV; readings in time order."""
    try:
        parse_line(_first_line(path), linear)
        log = _rtl_power(path, bands, tz, linear)
    except CsvError:
        log = _table(path)
    order = np.argsort(log.t_s, kind="stable")
    return RssiLog(log.t_s[order], log.channel[order], log.rssi_db[order], log.rejected, log.kind)

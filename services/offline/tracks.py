"""A flight log's track: positions and attitude on the log's own clock, from ArduPilot DataFlash (.bin, pymavlink's
DFReader), PX4 ULog (.ulg, pyulog), a MAVLink telemetry log (.tlog) or a CSV (time_s,lat,lon,alt_m[,roll_deg,
pitch_deg,yaw_deg]). offline/join.py pairs it with an RSSI log kept by another device.

Clocks: a .bin's records are placed on GPS time (DFReader, UTC after its leap seconds) once the GPS has a week; a
.ulg's boot clock is moved to UTC by its GPS messages' time_utc_usec; a .tlog's records carry the logging host's
Unix time; a CSV's time_s is Unix seconds. Positions: a .bin's EKF position (POS) where it has one, else its fixes.
"""

from __future__ import annotations

import contextlib
import csv
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from pymavlink import DFReader

log = logging.getLogger("rssiloc.join")
Array = npt.NDArray[np.float64]
DF_MAGIC = b"\xa3\x95\x80"  # a DataFlash log's first record: the FMT of FMT
MIN_FIX = 3  # GPS status / fix type: 3D
BIN_POSITIONS = ("POS", "GPS")  # preferred first
UNIX_2001_S = 1e9  # a time past this is a calendar time, not seconds since boot


@dataclass(frozen=True)
class Track:
    """t_s (N,) s on `clock`, increasing; lat, lon (N,) deg; alt_m (N,) MSL; rel_alt_m (N,) above the first
    position; att_t_s (K,) s and attitude_deg (K, 3) roll, pitch, yaw deg (K may be 0)."""

    t_s: Array
    lat: Array
    lon: Array
    alt_m: Array
    rel_alt_m: Array
    att_t_s: Array
    attitude_deg: Array
    clock: str


@dataclass(frozen=True)
class _Columns:
    """A log's columns as its loader read them, before cleaning: t (N,) s, lat, lon (N,) deg, alt (N,) m MSL, rel
    (N,) m above home (None: above the first finite altitude); att_t (K,) s and att (K, 3) roll, pitch, yaw deg."""

    t: list[float] | Array
    lat: list[float] | Array
    lon: list[float] | Array
    alt: list[float] | Array
    rel: list[float] | Array | None
    att_t: list[float] | Array
    att: list[list[float]] | Array


def _track(c: _Columns, clock: str, path: Path) -> Track:
    """Columns -> Track: finite rows only, in time order, repeated times dropped (first kept)."""
    cols = [np.asarray(v, dtype=float) for v in (c.t, c.lat, c.lon, c.alt)]
    finite_alt = cols[3][np.isfinite(cols[3])]
    rel_a = np.asarray(c.rel, dtype=float) if c.rel is not None else \
        cols[3] - (finite_alt[0] if finite_alt.size else 0.0)
    ok = np.isfinite(cols[0]) & np.isfinite(cols[1]) & np.isfinite(cols[2]) & np.isfinite(cols[3]) & \
        np.isfinite(rel_a) & (np.abs(cols[1]) <= 90) & (np.abs(cols[2]) <= 180) & ~((cols[1] == 0) & (cols[2] == 0))
    order = np.argsort(cols[0][ok], kind="stable")
    t_s, la, lo, al, re = (v[ok][order] for v in (*cols, rel_a))
    keep = np.concatenate(([True], np.diff(t_s) > 0)) if t_s.size else np.zeros(0, dtype=bool)
    if int(keep.sum()) < 2:
        raise ValueError(f"{path}: fewer than 2 positions in the log")
    at = np.asarray(c.att_t, dtype=float).reshape(-1)
    ad = np.asarray(c.att, dtype=float).reshape(-1, 3)
    aok = np.isfinite(at) & np.all(np.isfinite(ad), axis=1)
    ao = np.argsort(at[aok], kind="stable")
    at, ad = at[aok][ao], ad[aok][ao]
    akeep = np.concatenate(([True], np.diff(at) > 0)) if at.size else np.zeros(0, dtype=bool)
    return Track(t_s[keep], la[keep], lo[keep], al[keep], re[keep], at[akeep], ad[akeep], clock)


def _rows_columns(rows: Array, att_t: list[float], att: list[list[float]]) -> _Columns:
    """Columns of position rows (N, 5) t, lat, lon, alt, rel and the attitude read alongside them."""
    return _Columns(t=rows[:, 0], lat=rows[:, 1], lon=rows[:, 2], alt=rows[:, 3], rel=rows[:, 4], att_t=att_t, att=att)


class _DataFlash(DFReader.DFReader_binary):
    """DFReader's binary reader, closing its file when its constructor fails (DFReader leaves it open)."""

    def __init__(self, path: Path) -> None:
        try:
            super().__init__(str(path), zero_time_base=False)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        for part in ("data_map", "filehandle"):
            with contextlib.suppress(Exception):
                getattr(self, part).close()


def load_bin(path: Path) -> Track:
    """ArduPilot DataFlash: POS (else GPS fixes) and ATT, on DFReader's clock (GPS time once the GPS has a week)."""
    with open(path, "rb") as fh:
        if fh.read(3) != DF_MAGIC:
            raise ValueError(f"{path}: not a DataFlash log (it does not start with a FMT record)")
    try:
        df = _DataFlash(path)
    except Exception as exc:  # DFReader raises whatever its parse of a broken log hits
        raise ValueError(f"{path}: not a DataFlash log ({type(exc).__name__}: {exc})") from exc
    try:
        return _bin_track(df, path)
    finally:
        df.close()


def _bin_track(log: Any, path: Path) -> Track:
    rows: dict[str, list[tuple[float, float, float, float, float]]] = {k: [] for k in BIN_POSITIONS}
    att_t: list[float] = []
    att: list[list[float]] = []
    first_alt: float | None = None
    while True:
        try:
            m = log.recv_match(type=["POS", "GPS", "ATT"])
        except Exception:  # a record DFReader cannot unpack ends the readable part of the log
            break
        if m is None:
            break
        kind, t = m.get_type(), float(m._timestamp)
        if kind == "ATT":
            att_t.append(t)
            att.append([float(m.Roll), float(m.Pitch), float(m.Yaw)])
        elif kind == "POS":
            rows["POS"].append((t, float(m.Lat), float(m.Lng), float(m.Alt), float(m.RelHomeAlt)))
        elif kind == "GPS" and int(m.Status) >= MIN_FIX:
            first_alt = float(m.Alt) if first_alt is None else first_alt
            rows["GPS"].append((t, float(m.Lat), float(m.Lng), float(m.Alt), float(m.Alt) - first_alt))
    use = next((k for k in BIN_POSITIONS if len(rows[k]) >= 2), BIN_POSITIONS[0])
    cols = np.array(rows[use], dtype=float).reshape(-1, 5)
    # DFReader's clock is GPS time once a fix gave it a week, else seconds since boot
    clock = "GPS time (UTC)" if cols.size and cols[:, 0].max() > UNIX_2001_S else \
        "the autopilot's boot clock (no GPS time in the log)"
    return _track(_rows_columns(cols, att_t, att), clock, path)


def _quat_to_euler_deg(q: Array) -> Array:
    """(K, 4) w, x, y, z (body to NED) -> (K, 3) roll, pitch, yaw degrees (ZYX)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.degrees(np.column_stack((roll, pitch, yaw)))


def load_ulg(path: Path) -> Track:
    """PX4 ULog: vehicle_global_position (else the GPS topic) and vehicle_attitude, moved from the boot clock to UTC
    by the GPS topic's time_utc_usec."""
    from pyulog import ULog

    gps_topics = ("sensor_gps", "vehicle_gps_position")
    with open(path, "rb") as fh:  # our handle: pyulog leaves its own open when it raises
        try:
            ulog = ULog(fh, ["vehicle_global_position", "vehicle_attitude", *gps_topics])
        except Exception as exc:  # pyulog raises what its parse hits on a file that is not a ULog
            raise ValueError(f"{path}: not a ULog ({exc})") from exc
    topics = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}

    def degrees(d: dict[str, Array], name: str) -> Array:
        return np.asarray(d[f"{name}itude_deg"] if f"{name}itude_deg" in d else d[name] * 1e-7, dtype=float) \
            if name in ("lat", "lon") else np.asarray(d[name], dtype=float)

    utc_offset, clock = 0.0, "the autopilot's boot clock (no GPS time in the log)"
    for name in gps_topics:
        d = topics.get(name)
        if d is not None and "time_utc_usec" in d:
            good = np.asarray(d["time_utc_usec"]) > 0
            if good.any():
                utc_offset = float(np.median((d["time_utc_usec"][good] - d["timestamp"][good]) * 1e-6))
                clock = "GPS time (UTC)"
                break
    gp = topics.get("vehicle_global_position")
    if gp is not None and gp["timestamp"].size >= 2:
        t, lat, lon, alt = gp["timestamp"] * 1e-6, gp["lat"], gp["lon"], gp["alt"]
    else:
        d = next((topics[n] for n in gps_topics if n in topics), None)
        if d is None:
            raise ValueError(f"{path}: no position topic (vehicle_global_position, {', '.join(gps_topics)})")
        fix = np.asarray(d["fix_type"]) >= MIN_FIX
        alt_mm = d["altitude_msl_m"] if "altitude_msl_m" in d else d["alt"] * 1e-3
        t, lat, lon, alt = (np.asarray(v)[fix] for v in (d["timestamp"] * 1e-6, degrees(d, "lat"),
                                                          degrees(d, "lon"), alt_mm))
    va = topics.get("vehicle_attitude")
    att_t = va["timestamp"] * 1e-6 + utc_offset if va is not None else np.zeros(0)
    att = _quat_to_euler_deg(np.column_stack([va[f"q[{k}]"] for k in range(4)])) if va is not None \
        else np.zeros((0, 3))
    return _track(_Columns(t=np.asarray(t) + utc_offset, lat=lat, lon=lon, alt=alt, rel=None, att_t=att_t, att=att),
                  clock, path)


def load_tlog(path: Path) -> Track:
    """MAVLink telemetry log: GLOBAL_POSITION_INT and ATTITUDE, on the records' logging time (the host's clock),
    read by ingest's own tlog reader and framer (damaged records skipped)."""
    from rssiloc.services.ingest.reader import MessageReader
    from rssiloc.services.ingest.sources import TlogSource
    from rssiloc.services.runtime.bus.counters import Counters

    counters = Counters(log)
    reader = MessageReader(counters)
    rows: list[tuple[float, float, float, float, float]] = []
    att_t: list[float] = []
    att: list[list[float]] = []
    for stamp_us, frame in TlogSource(str(path), "asfast", lambda detail: counters.reject("garbage", detail)).records():
        for m in reader.unit(frame):
            kind = m.get_type()
            if kind == "ATTITUDE":
                att_t.append(stamp_us * 1e-6)
                att.append([math.degrees(m.roll), math.degrees(m.pitch), math.degrees(m.yaw)])
            elif kind == "GLOBAL_POSITION_INT":
                rows.append((stamp_us * 1e-6, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, m.relative_alt * 1e-3))
    cols = np.array(rows, dtype=float).reshape(-1, 5)
    return _track(_rows_columns(cols, att_t, att), "the logging host's clock", path)


def load_csv_track(path: Path) -> Track:
    """time_s (Unix s), lat, lon, alt_m (above home) and optionally roll_deg, pitch_deg, yaw_deg."""
    with open(path, newline="", encoding="utf-8-sig", errors="replace") as fh:
        rows = list(csv.DictReader(fh))
    need = ("time_s", "lat", "lon", "alt_m")
    if not rows or any(c not in rows[0] for c in need):
        raise ValueError(f"{path}: a track CSV needs the columns {','.join(need)}")

    def col(name: str) -> Array:
        out = np.full(len(rows), np.nan)
        for i, r in enumerate(rows):
            with contextlib.suppress(ValueError):  # not a number: NaN, the row is dropped
                out[i] = float(r.get(name) or "nan")
        return out

    t, alt = col("time_s"), col("alt_m")
    att = np.column_stack([col(c) for c in ("roll_deg", "pitch_deg", "yaw_deg")])
    return _track(_Columns(t=t, lat=col("lat"), lon=col("lon"), alt=alt, rel=alt, att_t=t, att=att),
                  "the CSV's time_s (Unix s)", path)


TRACK_LOADERS = {".bin": load_bin, ".ulg": load_ulg, ".tlog": load_tlog, ".csv": load_csv_track}


def load_track(path: Path) -> Track:
    """Any supported flight log's track; ValueError with the reason when it has none."""
    loader = TRACK_LOADERS.get(path.suffix.lower())
    if loader is None:
        raise ValueError(f"{path}: unsupported flight log (known: {', '.join(sorted(TRACK_LOADERS))})")
    return loader(path)

"""Decoded MAVLink messages -> the RssiSample and VehiclePosition messages to publish (no I/O, no Zenoh).

`Decoder.on_message` per message; what each message becomes, and every counter, is docs/ARCHITECTURE.md's
"Ingest's decoder, message by message".
"""

from __future__ import annotations

import logging
from collections import Counter, OrderedDict, deque
from dataclasses import dataclass, field
from typing import Any

from rssiloc.schemas import keys
from rssiloc.schemas.messages import AutopilotState, RssiSample, VehiclePosition
from rssiloc.services.ingest import autopilot
from rssiloc.services.ingest.clock import BootClock, Update
from rssiloc.services.ingest.validate import JumpGuard, TimeGuard, check_position, check_rssi, check_time
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.mavlink.attitude_track import Attitude, AttitudeTrack, wire_degrees
from rssiloc.services.runtime.mavlink.attitude_track import valid as valid_attitude
from rssiloc.services.runtime.mavlink.positions import MAX_GAP_S, Fix, Miss, PositionTrack

INT16_MAX = 32767  # RSSI_SCAN: no reading on this channel
INT32_MAX = 2147483647  # RSSI_SCAN: the scan carries no position
UINT16_MAX = 65535  # GLOBAL_POSITION_INT.hdg: heading unknown
PENDING_HORIZON_S = 5.0  # a position-less scan waits this long (in scan time) for a fix after it
MAX_PENDING_SCANS = 2000  # ~ minutes of scans at the radio's rate; bounds memory if fixes stop altogether
MAX_PENDING_FIXES = 600  # fixes held until the first SYSTEM_TIME: minutes at ArduPilot's 4 Hz
REBOOT_BACKSTEP_MS = 10_000  # boot time going back more is a reboot; a real tlog repeats 1.2 s of old frames
MAX_SYSTEMS = 64  # MAVLink system ids tracked (vehicles, clocks): a swarm's worth; memory stays bounded
DEFAULT_POSITION_RATE_HZ = 5.0  # a map needs a few updates per second, not the autopilot's full stream

Output = tuple[str, RssiSample | VehiclePosition | AutopilotState]
log = logging.getLogger("rssiloc.ingest.decoder")

@dataclass(slots=True)
class _Scan:
    t_ns: int
    readings: list[tuple[int, float]]  # (channel, rssi dBm)


@dataclass(slots=True)
class _Vehicle:
    vid: str
    track: PositionTrack
    scan_time: TimeGuard = field(default_factory=TimeGuard)
    fix_time: TimeGuard = field(default_factory=TimeGuard)
    scan_jump: JumpGuard = field(default_factory=JumpGuard)
    fix_jump: JumpGuard = field(default_factory=JumpGuard)
    pending_scans: deque[_Scan] = field(default_factory=deque)
    pending_fixes: deque[tuple[int, Any]] = field(default_factory=deque)  # (time_boot_ms, GLOBAL_POSITION_INT)
    attitudes: AttitudeTrack = field(default_factory=AttitudeTrack)
    last_boot_ms: int | None = None
    last_published_ns: int | None = None
    newest_ns: int | None = None  # newest accepted scan or fix time: the vehicle's source clock
    home_amsl_m: float | None = None  # alt - rel_alt of the newest fix: home's altitude above mean sea level
    autopilot_ids: tuple[int, int] | None = None  # (system, component) of the autopilot's heartbeat
    mode: str | None = None
    counts: Counter[str] = field(default_factory=Counter)  # this vehicle's share of the decoder's counters


class Decoder:
    """Feeds on decoded MAVLink messages (pymavlink objects or anything with the same attributes).

    `on_message(msg)` takes an object with get_type() and get_srcSystem(); the typed entry points take the system id
    and an object with the message's fields. Each returns the (key, message) pairs to publish, in source-time order.
    """

    def __init__(self, counters: Counters, vehicle: str | None = None,
                 position_rate_hz: float = DEFAULT_POSITION_RATE_HZ, max_gap_s: float = MAX_GAP_S) -> None:
        if vehicle is not None:
            keys.position(vehicle)  # raises ValueError for an invalid or reserved id
        self.counters = counters
        self._fixed = vehicle
        self._period_ns = int(1e9 / position_rate_hz) if position_rate_hz > 0 else 0
        self._max_gap_s = max_gap_s
        self._vehicles: OrderedDict[int, _Vehicle] = OrderedDict()  # least recently heard first
        self._clocks: OrderedDict[int, BootClock] = OrderedDict()
        self.shared: Counter[str] = Counter()  # counts that belong to no vehicle
        self.newest_t_ns = 0
        self.created = 0  # vehicles made so far: a caller sees a new one without listing them
        # vid -> (newest source time ns, home AMSL m or None): plain dict reads, safe from another thread
        self.clocks: dict[str, tuple[int, float | None]] = {}
        self.fixes: dict[str, tuple[int, float, float]] = {}  # vid -> newest accepted fix (t_ns, lat, lon degrees)

    @property
    def vehicle_ids(self) -> list[str]:
        return [v.vid for v in self._vehicles.values()]

    def autopilot_of(self, vid: str) -> tuple[int, int] | None:
        """(system id, component id) of the vehicle's autopilot, None before its first heartbeat."""
        for v in self._vehicles.values():
            if v.vid == vid:
                return v.autopilot_ids
        return None

    def vehicle_counters(self, vid: str) -> dict[str, int]:
        """The counters of one vehicle ({} for a vehicle not tracked)."""
        for v in self._vehicles.values():
            if v.vid == vid:
                return dict(v.counts)
        return {}

    # -- counting -----------------------------------------------------------------------------------------------
    def _add(self, v: _Vehicle | None, name: str, n: int = 1) -> None:
        self.counters.add(name, n)
        (self.shared if v is None else v.counts)[name] += n

    def _reject(self, v: _Vehicle | None, reason: str, detail: str) -> None:
        self.counters.reject(reason, detail)
        (self.shared if v is None else v.counts)[f"rejected_{reason}"] += 1

    # -- dispatch -----------------------------------------------------------------------------------------------
    def on_message(self, msg: Any) -> list[Output]:
        """Never raises: a message that breaks the decoder is one counted rejection (`internal_error`)."""
        try:
            return self._dispatch(msg)
        except Exception as exc:
            self._reject(None, "internal_error", f"{type(exc).__name__}: {exc}")
            return []

    def _dispatch(self, msg: Any) -> list[Output]:
        kind = msg.get_type()
        if kind == "RSSI_SCAN":
            return self.on_rssi_scan(msg.get_srcSystem(), msg)
        if kind == "GLOBAL_POSITION_INT":
            return self.on_global_position(msg.get_srcSystem(), msg)
        if kind == "SYSTEM_TIME":
            return self.on_system_time(msg.get_srcSystem(), msg)
        if kind == "ATTITUDE":
            return self.on_attitude(msg.get_srcSystem(), msg)
        if kind == "HEARTBEAT":
            return self.on_heartbeat(msg.get_srcSystem(), msg.get_srcComponent(), msg)
        return []

    def finish(self) -> list[Output]:
        """End of input: whatever still waits for a fix or a clock is rejected and counted."""
        for v in self._vehicles.values():
            self._drop_pending(v, "input ended")
        return []

    def _drop_pending(self, v: _Vehicle, why: str) -> None:
        while v.pending_scans:
            self._reject(v, "no_position", f"{v.vid}: {why} before a fix after the scan")
            v.pending_scans.popleft()
        while v.pending_fixes:
            self._reject(v, "no_time_sync", f"{v.vid}: {why} before a SYSTEM_TIME with UNIX time")
            v.pending_fixes.popleft()

    def _vehicle(self, sysid: int) -> _Vehicle | None:
        v = self._vehicles.get(sysid)
        if v is not None:
            self._vehicles.move_to_end(sysid)
            return v
        if self._fixed is not None:
            if self._vehicles:
                self._reject(None, "other_system", f"system {sysid} is not vehicle {self._fixed}")
                return None
            vid = self._fixed
        else:
            vid = f"v{sysid}"
        if len(self._vehicles) >= MAX_SYSTEMS:
            _, old = self._vehicles.popitem(last=False)
            self._drop_pending(old, "evicted")
            self._add(None, "evicted_systems")
            self.clocks.pop(old.vid, None)
            self.fixes.pop(old.vid, None)
        v = _Vehicle(vid, PositionTrack(self._max_gap_s))
        self._vehicles[sysid] = v
        self.created += 1
        return v

    def _clock(self, sysid: int) -> BootClock:
        clock = self._clocks.get(sysid)
        if clock is not None:
            self._clocks.move_to_end(sysid)
            return clock
        if len(self._clocks) >= MAX_SYSTEMS:
            self._clocks.popitem(last=False)
        clock = self._clocks[sysid] = BootClock()
        return clock

    def _seen(self, t_ns: int, v: _Vehicle | None = None) -> None:
        if t_ns > self.newest_t_ns:
            self.newest_t_ns = t_ns
        if v is not None:
            if v.newest_ns is None or t_ns > v.newest_ns:
                v.newest_ns = t_ns
            self.clocks[v.vid] = (v.newest_ns, v.home_amsl_m)

    # -- HEARTBEAT ----------------------------------------------------------------------------------------------
    def on_heartbeat(self, sysid: int, compid: int, m: Any) -> list[Output]:
        if not autopilot.is_autopilot(compid, int(m.type), int(m.autopilot)):
            self._add(None, "heartbeats_other")
            return []
        v = self._vehicle(sysid)
        if v is None:
            return []
        v.autopilot_ids = (sysid, compid)
        if v.newest_ns is None:
            self._add(v, "heartbeats_unsynced")
            return []
        self._add(v, "heartbeats")
        st = autopilot.state(v.newest_ns, v.vid, m)
        if st.mode != v.mode:
            if v.mode is not None:
                self._add(v, "mode_changes")
            n = v.counts["mode_changes"]
            if n <= 50 or n % 1000 == 0:  # a pilot's switches, all; a hostile stream's flood, sampled
                log.info("%s: autopilot mode %s -> %s (guided %s, armed %s)", v.vid, v.mode, st.mode, st.guided,
                         st.armed)
            v.mode = st.mode
        return [(keys.autopilot(v.vid), st)]

    # -- RSSI_SCAN ----------------------------------------------------------------------------------------------
    def on_rssi_scan(self, sysid: int, m: Any) -> list[Output]:
        v = self._vehicle(sysid)
        if v is None:
            return []
        self._add(v, "scans")
        t_us = int(m.time_usec)
        t_ns = t_us * 1000
        reason = v.scan_time.check(t_ns)
        if reason:
            self._reject(v, reason, f"{v.vid}: RSSI_SCAN at {t_us} us")
            return []
        readings: list[tuple[int, float]] = []
        for channel, raw in enumerate(m.rssi):
            if raw == INT16_MAX:
                continue
            dbm = raw / 100.0
            bad = check_rssi(dbm)
            if bad:
                self._reject(v, bad, f"{v.vid} channel {channel}: {dbm} dBm")
                continue
            readings.append((channel, dbm))
        if m.lat == INT32_MAX and m.lon == INT32_MAX:
            self._scan_time(v, t_ns)
            return self._place(v, _Scan(t_ns, readings)) if readings else []
        lat, lon = m.lat / 1e7, m.lon / 1e7
        alt_m, rel_alt_m = m.alt / 1000.0, m.relative_alt / 1000.0
        bad = check_position(lat, lon, alt_m, rel_alt_m) or v.scan_jump.check(t_ns, lat, lon)
        if bad:
            self._reject(v, bad, f"{v.vid}: RSSI_SCAN at {lat}, {lon}, {alt_m} m")
            return []
        self._scan_time(v, t_ns)
        return self._samples(v, _Scan(t_ns, readings), Fix(t_ns, lat, lon, alt_m, rel_alt_m))

    def _scan_time(self, v: _Vehicle, t_ns: int) -> None:
        if v.scan_time.accept(t_ns):  # a new timeline: the scans of the old one can no longer meet a fix
            self._add(v, "time_jumps")
            while v.pending_scans:
                self._reject(v, "no_position", f"{v.vid}: the scan clock jumped before a fix after the scan")
                v.pending_scans.popleft()
            v.newest_ns = None  # a new timeline: the vehicle's clock restarts with it
        self._seen(t_ns, v)

    def _samples(self, v: _Vehicle, scan: _Scan, at: Fix) -> list[Output]:
        out: list[Output] = []
        att = v.attitudes.at(scan.t_ns)
        roll, pitch, yaw = (None, None, None) if att is None else wire_degrees(att)
        for channel, dbm in scan.readings:
            out.append((keys.rssi(v.vid, channel),
                        RssiSample(scan.t_ns, v.vid, channel, at.lat, at.lon, at.alt_m, at.rel_alt_m, dbm,
                                   roll, pitch, yaw)))
        self._add(v, "samples", len(out))
        return out

    def _place(self, v: _Vehicle, scan: _Scan) -> list[Output]:
        """A position-less scan: interpolate now, wait for the next fix, or reject."""
        horizon = scan.t_ns - int(PENDING_HORIZON_S * 1e9)
        while v.pending_scans and v.pending_scans[0].t_ns < horizon:
            v.pending_scans.popleft()
            self._reject(v, "no_position", f"{v.vid}: no fix came within {PENDING_HORIZON_S} s of a scan")
        where = v.track.at(scan.t_ns)
        if where is Miss.PENDING:
            if len(v.pending_scans) >= MAX_PENDING_SCANS:
                v.pending_scans.popleft()
                self._reject(v, "no_position", f"{v.vid}: more than {MAX_PENDING_SCANS} scans wait for a fix")
            v.pending_scans.append(scan)
            return []
        return self._resolve(v, scan, where)

    def _resolve(self, v: _Vehicle, scan: _Scan, where: Fix | Miss) -> list[Output]:
        if isinstance(where, Miss):
            self._reject(v, where.value, f"{v.vid}: no position for the scan at {scan.t_ns} ns")
            return []
        self._add(v, "scans_interpolated")
        return self._samples(v, scan, where)

    # -- ATTITUDE -----------------------------------------------------------------------------------------------
    def on_attitude(self, sysid: int, m: Any) -> list[Output]:
        v = self._vehicles.get(sysid)
        if v is None:
            return []  # a system is a vehicle once it sends a scan or a fix: until then nothing to refine
        roll, pitch, yaw = float(m.roll), float(m.pitch), float(m.yaw)
        if not valid_attitude(roll, pitch, yaw):
            self._reject(v, "bad_attitude", f"{v.vid}: ATTITUDE {roll}, {pitch}, {yaw} rad")
            return []
        t_ns = self._clock(sysid).to_unix_ns(int(m.time_boot_ms))
        if t_ns is None:
            self._add(v, "attitudes_unsynced")
            return []
        if check_time(t_ns):
            self._reject(v, "bad_time", f"{v.vid}: ATTITUDE at {t_ns} ns")
            return []
        if v.attitudes.add(Attitude(t_ns, roll, pitch, yaw)):
            self._add(v, "attitudes")
        return []

    # -- SYSTEM_TIME --------------------------------------------------------------------------------------------
    def on_system_time(self, sysid: int, m: Any) -> list[Output]:
        clock = self._clock(sysid)
        was_known = clock.known
        v = self._vehicles.get(sysid)
        got = clock.update(int(m.time_unix_usec), int(m.time_boot_ms))
        if got is Update.UNSET:
            self._add(v, "system_time_unset")
            return []
        if got is Update.BAD:
            self._reject(v, "bad_time", f"system {sysid}: SYSTEM_TIME time_unix_usec {m.time_unix_usec}")
            return []
        if got is Update.HELD:
            self._reject(v, "system_time_jump", f"system {sysid}: SYSTEM_TIME {m.time_unix_usec} us at boot "
                                                f"{m.time_boot_ms} ms disagrees with the clock (held)")
            return []
        if got is Update.JUMPED:
            self._add(v, "clock_jumps")
            if v is not None:
                v.attitudes = AttitudeTrack()  # mapped with the old offset
        if was_known or v is None or not v.pending_fixes:
            return []
        out: list[Output] = []
        while v.pending_fixes:
            boot_ms, fix_msg = v.pending_fixes.popleft()
            t_ns = clock.to_unix_ns(boot_ms)
            assert t_ns is not None
            out += self._accept_fix(v, t_ns, fix_msg)
        return out

    # -- GLOBAL_POSITION_INT ------------------------------------------------------------------------------------
    def on_global_position(self, sysid: int, m: Any) -> list[Output]:
        v = self._vehicle(sysid)
        if v is None:
            return []
        self._add(v, "fixes")
        clock = self._clock(sysid)
        boot_ms = int(m.time_boot_ms)
        if v.last_boot_ms is not None and boot_ms + REBOOT_BACKSTEP_MS < v.last_boot_ms:
            self._add(v, "autopilot_reboots")
            clock.reset()
            while v.pending_fixes:
                v.pending_fixes.popleft()
                self._reject(v, "no_time_sync", f"{v.vid}: autopilot rebooted before its clock was known")
        v.last_boot_ms = boot_ms
        lat, lon = m.lat / 1e7, m.lon / 1e7
        bad = check_position(lat, lon, m.alt / 1000.0, m.relative_alt / 1000.0)
        if bad:
            self._reject(v, bad, f"{v.vid}: GLOBAL_POSITION_INT at {lat}, {lon} (boot {boot_ms} ms)")
            return []
        t_ns = clock.to_unix_ns(boot_ms)
        if t_ns is None:
            if len(v.pending_fixes) >= MAX_PENDING_FIXES:
                v.pending_fixes.popleft()
                self._reject(v, "no_time_sync", f"{v.vid}: more than {MAX_PENDING_FIXES} fixes wait for a clock")
            v.pending_fixes.append((boot_ms, m))
            return []
        return self._accept_fix(v, t_ns, m)

    def _accept_fix(self, v: _Vehicle, t_ns: int, m: Any) -> list[Output]:
        lat, lon = m.lat / 1e7, m.lon / 1e7
        alt_m, rel_alt_m = m.alt / 1000.0, m.relative_alt / 1000.0
        bad = v.fix_time.check(t_ns) or v.fix_jump.check(t_ns, lat, lon)
        if bad:
            self._reject(v, bad, f"{v.vid}: GLOBAL_POSITION_INT at {t_ns} ns, {lat}, {lon}")
            return []
        if v.fix_time.accept(t_ns):  # a new timeline: the old track cannot bracket its scans
            self._add(v, "time_jumps")
            v.track = PositionTrack(self._max_gap_s)
            v.last_published_ns = None
            v.newest_ns = None
        v.home_amsl_m = alt_m - rel_alt_m
        self._seen(t_ns, v)
        self.fixes[v.vid] = (t_ns, lat, lon)
        fix = Fix(t_ns, lat, lon, alt_m, rel_alt_m)
        v.track.add(fix)
        out: list[Output] = []
        while v.pending_scans and v.pending_scans[0].t_ns <= t_ns:
            scan = v.pending_scans.popleft()
            out += self._resolve(v, scan, v.track.at(scan.t_ns))
        if v.last_published_ns is None or t_ns - v.last_published_ns >= self._period_ns:
            v.last_published_ns = t_ns
            hdg = int(m.hdg)
            out.append((keys.position(v.vid), VehiclePosition(
                t_ns, v.vid, lat, lon, alt_m, rel_alt_m, m.vx / 100.0, m.vy / 100.0, m.vz / 100.0,
                hdg / 100.0 if hdg < 36000 else None)))
            self._add(v, "positions")
        else:
            self._add(v, "positions_decimated")
        return out

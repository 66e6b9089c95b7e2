"""A companion's MAVLink side (the sensor's; the simulator's radio world around a real autopilot): hears the autopilot
(HEARTBEAT: its system id; SYSTEM_TIME: the clock; GLOBAL_POSITION_INT: fixes; ATTITUDE: roll, pitch and yaw) on
`--mavlink CONN`, and sends RSSI_SCAN and its own 1 Hz HEARTBEAT as component 191 (MAV_COMP_ID_ONBOARD_COMPUTER) of
the autopilot's system, so that ingest files the scans under that vehicle.

RSSI_SCAN as the dialect packs it (schemas/mavlink/rssiloc.xml; services/simulator/mavlink_out.py does the same):
time_usec UNIX us; lat/lon degE7 and alt/relative_alt mm, or lat = lon = INT32_MAX (alt 0) when the scan carries no
position (ingest then interpolates GLOBAL_POSITION_INT); rssi[8] centi-dB, INT16_MAX for a channel without a reading.
With `--signing-key` every frame is signed (mavlink_signing.py), as ingest's `--signing-key` demands. RSSI_SCAN
carries no unit: it is declared dBm; uncalibrated SDR power goes into it as dBFS + the gain offset (docs/results.md:
the estimator's self-calibration absorbs the offset).
"""

from __future__ import annotations

import contextlib
import logging
import time
from dataclasses import dataclass
from typing import Any

from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from rssiloc.services.runtime.mavlink import signing
from rssiloc.services.runtime.mavlink.attitude_track import Attitude, AttitudeTrack
from rssiloc.services.runtime.mavlink.attitude_track import valid as valid_attitude
from rssiloc.services.runtime.mavlink.clock import SourceClock
from rssiloc.services.runtime.mavlink.fix_track import Fix, FixTrack
from rssiloc.services.runtime.mavlink.link import open_link
from rssiloc.services.runtime.mavlink.stream_requests import StreamRequests

log = logging.getLogger("rssiloc.sensor.mavlink")
INT16_MAX, INT32_MAX = 2**15 - 1, 2**31 - 1
DEFAULT_SYSID = 1  # ArduPilot's and PX4's SYSID_THISMAV default, until the autopilot's HEARTBEAT says otherwise
HEARTBEAT_S = 1.0  # MAVLink's heartbeat rate for a component
READ_BURST = 500  # messages read per poll, so one busy link never starves the receiver
NEW_TIMELINE_NS = 10 * 10**9  # an ATTITUDE this far behind the newest starts a new timeline


@dataclass(frozen=True)
class Scan:
    """One window's result: `t_ns` (source time, UNIX ns), (8,) values in dB (None = no reading), `readings`."""

    t_ns: int
    values: tuple[float | None, ...]
    readings: int


def centi(values: tuple[float | None, ...]) -> list[int]:
    """(8,) dB values (None = no reading) -> RSSI_SCAN's int16 centi-dB, INT16_MAX = no reading."""
    out = []
    for v in values:
        out.append(INT16_MAX if v is None else max(-INT16_MAX - 1, min(INT16_MAX - 1, round(v * 100.0))))
    return out


@dataclass(frozen=True, kw_only=True)
class SideConfig:
    """How a MavlinkSide is set up: the links it hears and sends on, as which system, signed or not."""

    conn: str  # the autopilot's link, heard and written
    send_scans: bool  # RSSI_SCAN goes out (always, with `out_conn`)
    out_conn: str | None = None  # RSSI_SCAN goes here instead of `conn` (the heartbeat to both)
    sysid: int | None = None  # the autopilot's system id; None: from its HEARTBEAT (DEFAULT_SYSID until heard)
    secret: bytes | None = None  # MAVLink 2 signing secret: every frame written is signed
    request_streams: bool = True  # ask the autopilot for the messages it does not stream (StreamRequests)


class MavlinkSide:
    """One link to hear the autopilot on (`conn`), optionally another to send scans to (`out_conn`)."""

    def __init__(self, config: SideConfig, counters: Counters, clock: SourceClock, track: FixTrack) -> None:
        self.mod = mavlink_dialect.load()
        self.secret = config.secret
        self.counters, self.clock, self.track = counters, clock, track
        self.attitudes = AttitudeTrack()
        self.fixed_sysid = config.sysid
        self.sysid = config.sysid if config.sysid is not None else DEFAULT_SYSID
        self.autopilot_heard = config.sysid is not None
        self.comp = int(self.mod.MAV_COMP_ID_ONBOARD_COMPUTER)
        conn, out_conn = config.conn, config.out_conn
        kwargs: dict[str, Any] = {"autoreconnect": True} if not conn.startswith(("udp", "tcp")) else {}
        self.link = open_link(conn, source_system=self.sysid, source_component=self.comp, **kwargs)
        self.out = (open_link(out_conn, source_system=self.sysid, source_component=self.comp, input=False)
                    if out_conn else None)
        self.send_scans = config.send_scans or self.out is not None
        self._enc = self._encoder()
        self._next_heartbeat = 0.0
        # on a port of its own, a real autopilot streams nothing until asked (runtime/mavlink/stream_requests.py)
        self.streams = StreamRequests(enabled=config.request_streams)

    def _encoder(self) -> Any:
        enc = self.mod.MAVLink(None, self.sysid, self.comp)
        enc.WIRE_PROTOCOL_VERSION = "2.0"
        if self.secret is not None:
            signing.enable(enc, self.secret)
        return enc

    def fileno(self) -> int | None:
        fd = getattr(self.link, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    # -- hearing the autopilot ------------------------------------------------------------------------------------
    def poll(self) -> None:
        for _ in range(READ_BURST):
            try:
                msg = self.link.recv_msg()
            except Exception as exc:  # a serial link that went away: pymavlink reconnects it
                self.counters.add("link_errors")
                log.warning("link: %s: %s", type(exc).__name__, exc)
                break
            if msg is None:
                break
            try:
                self.streams.on_message(msg, time.monotonic())
                self._on_message(msg)
            except Exception as exc:  # nothing the autopilot sends stops the sensor
                self.counters.reject("internal_error", f"{msg.get_type()}: {type(exc).__name__}: {exc}")
        self._request_streams()

    def _request_streams(self) -> None:
        """The stream requests that are due, to the autopilot's link (never the scans' `out`)."""
        for _target, name, fields in self.streams.due(time.monotonic()):
            try:
                msg = getattr(self._enc, f"{name.lower()}_encode")(**fields)
                signing.refresh(self._enc)
                buf = bytes(msg.pack(self._enc))
                self._enc.seq = (self._enc.seq + 1) % 256
                self.link.write(buf)
                self.counters.add("stream_requests")
            except Exception as exc:  # a link that cannot take them: counted, never fatal
                self.counters.add("stream_request_errors")
                log.debug("stream request: %s: %s", type(exc).__name__, exc)

    def _is_autopilot(self, msg: Any) -> bool:
        return bool(msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == self.mod.MAV_COMP_ID_AUTOPILOT1)

    def _on_message(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.counters.add("link_bad_data")
        elif kind == "HEARTBEAT":
            if (not self.autopilot_heard and msg.get_srcComponent() == self.mod.MAV_COMP_ID_AUTOPILOT1
                    and msg.autopilot != self.mod.MAV_AUTOPILOT_INVALID and msg.type != self.mod.MAV_TYPE_GCS):
                self.autopilot_heard = True
                if msg.get_srcSystem() != self.sysid:
                    self.sysid = int(msg.get_srcSystem())
                    self._enc = self._encoder()
                log.info("autopilot: system %d", self.sysid)
        elif kind == "SYSTEM_TIME" and self._is_autopilot(msg):
            if self.clock.on_system_time(time.monotonic_ns(), int(msg.time_unix_usec), int(msg.time_boot_ms)):
                self.counters.add("system_times")
        elif kind == "GLOBAL_POSITION_INT" and self._is_autopilot(msg):
            t_ns = self.clock.boot_to_unix_ns(int(msg.time_boot_ms))
            if t_ns is None:
                self.counters.add("fixes_unsynced")
                return
            lat, lon = msg.lat / 1e7, msg.lon / 1e7
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0) or (msg.lat == 0 and msg.lon == 0):
                self.counters.reject("bad_fix", f"{lat}, {lon}")
                return
            self.track.add(Fix(t_ns, lat, lon, msg.alt / 1000.0, msg.relative_alt / 1000.0))
            self.counters.add("fixes")
        elif kind == "ATTITUDE" and self._is_autopilot(msg):
            t_ns = self.clock.boot_to_unix_ns(int(msg.time_boot_ms))
            roll, pitch, yaw = float(msg.roll), float(msg.pitch), float(msg.yaw)
            if t_ns is None or not valid_attitude(roll, pitch, yaw):
                return
            newest = self.attitudes.newest_ns
            if newest is not None and t_ns < newest - NEW_TIMELINE_NS:  # a reboot or a clock set back: start afresh
                self.attitudes = AttitudeTrack()
            if self.attitudes.add(Attitude(t_ns, roll, pitch, yaw)):
                self.counters.add("attitudes")

    # -- sending --------------------------------------------------------------------------------------------------
    def _write(self, buf: bytes) -> None:
        target = self.out if self.out is not None else self.link
        try:
            target.write(buf)
        except OSError as exc:  # the receiver is not up (udpout ECONNREFUSED) or the port went away
            self.counters.add("link_errors")
            log.debug("write: %s", exc)

    def heartbeat(self) -> None:
        now = time.monotonic()
        if now < self._next_heartbeat:
            return
        self._next_heartbeat = now + HEARTBEAT_S
        m = self.mod
        msg = self._enc.heartbeat_encode(m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_AUTOPILOT_INVALID, 0, 0,
                                         m.MAV_STATE_ACTIVE)
        signing.refresh(self._enc)
        buf = bytes(msg.pack(self._enc))
        self._enc.seq = (self._enc.seq + 1) % 256
        self._write(buf)
        if self.out is not None:  # the autopilot side hears us too (a router learns our address from it)
            try:
                self.link.write(buf)
            except OSError:
                self.counters.add("link_errors")

    def send_scan(self, scan: Scan, fix: Fix | None) -> None:
        if fix is None:
            lat = lon = INT32_MAX
            alt = rel = 0
        else:
            lat, lon = round(fix.lat * 1e7), round(fix.lon * 1e7)
            alt, rel = round(fix.alt_m * 1000.0), round(fix.rel_alt_m * 1000.0)
        msg = self._enc.rssi_scan_encode(scan.t_ns // 1000, lat, lon, alt, rel, centi(scan.values))
        signing.refresh(self._enc)
        buf = bytes(msg.pack(self._enc))
        self._enc.seq = (self._enc.seq + 1) % 256
        self._write(buf)
        self.counters.add("scans_sent")

    def close(self) -> None:
        for link in (self.link, self.out):
            if link is not None:
                with contextlib.suppress(Exception):  # closing a link that already failed
                    link.close()

"""The sensor service's state between its source and its outputs: readings into windows, scans waiting for their
fix, RSSI_SCAN on MAVLink and RssiSample on Zenoh, the status."""

from __future__ import annotations

import argparse
import logging
import time
from collections import deque

from rssiloc import __version__
from rssiloc.schemas import keys
from rssiloc.schemas.messages import T_NS_MAX, RssiSample, ServiceStatus
from rssiloc.services.runtime.bus.service import default_instance
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.mavlink.attitude_track import wire_degrees
from rssiloc.services.runtime.mavlink.clock import SourceClock
from rssiloc.services.runtime.mavlink.companion_link import MavlinkSide
from rssiloc.services.runtime.mavlink.fix_track import Fix, FixTrack, Miss
from rssiloc.services.sensor.csv_log import CsvLog
from rssiloc.services.sensor.sources import Source
from rssiloc.services.sensor.windows import Scan, Windower

log = logging.getLogger("rssiloc.sensor")
SERVICE = "sensor"
PENDING_S = 3.0  # source seconds a scan waits for the fix after it (--with-position, --zenoh-publish)
UNIX_2015_NS = 1_420_070_400 * 10**9  # ingest's earliest valid time
RSSI_RANGE_DB = (-130.0, 0.0)  # what ingest accepts (services/ingest/validate.py): refused here first, and counted


class Sensor:
    """The service's state between the source and the outputs (thin: the logic lives in the modules)."""

    def __init__(self, bus: Bus, args: argparse.Namespace, source: Source, side: MavlinkSide,
                 clock: SourceClock, track: FixTrack, csv_log: CsvLog | None = None) -> None:
        self.bus, self.args, self.source, self.side, self.clock, self.track = bus, args, source, side, clock, track
        self.csv_log = csv_log
        self.counters = bus.counters
        self.windows = Windower(args.window_s, args.reduce, args.grace_s)
        self.pending: deque[Scan] = deque()
        self.clock_state = clock.state
        self.newest_t_ns = 0
        self.instance = args.instance or default_instance()
        self._hinted = False

    @property
    def vehicle(self) -> str:
        return str(self.args.vehicle or f"v{self.side.sysid}")

    def now(self) -> int:
        return self.clock.now(time.monotonic_ns(), time.time_ns())

    def step(self) -> bool:
        """One turn of the loop; False when the input has ended."""
        self.side.poll()
        scans: list[Scan] = []
        if self.source.live and self.clock.state != self.clock_state:  # the autopilot's clock replaces the host's
            self.clock_state = self.clock.state
            self.counters.add("clock_source_changes")
            scans += self.windows.restart()
        readings = self.source.poll(self.now)
        if readings is None:
            return False
        lo, hi = RSSI_RANGE_DB
        for t_ns, channel, value in readings:
            if not UNIX_2015_NS <= t_ns < T_NS_MAX:  # a file's date from before GPS time, or past the schemas' end
                self.counters.reject("bad_time", f"channel {channel} at {t_ns} ns")
                continue
            db = value + self.args.gain_offset_db
            if not lo <= db <= hi:
                self.counters.reject("rssi_range", f"channel {channel}: {db:.2f} dB")
                if not self._hinted:
                    self._hinted = True
                    log.warning("readings must lie in %g..%g dB once --gain-offset-db (%g) is added: set it so "
                                "that they do", lo, hi, self.args.gain_offset_db)
                continue
            self.counters.add("readings")
            scans += self.windows.add(t_ns, channel, db)
        if self.source.live:
            scans += self.windows.tick(self.now())
        self.emit(scans)
        self.resolve(final=False)
        self.side.heartbeat()
        return True

    def emit(self, scans: list[Scan]) -> None:
        for scan in scans:
            self.counters.add("windows")
            if self.source.live and not self.clock.synced:
                self.counters.add("windows_host_clock")  # no SYSTEM_TIME yet: the companion computer's clock
            self.newest_t_ns = max(self.newest_t_ns, scan.t_ns)
            if self.csv_log is not None:
                self.csv_log.write(scan)
            if self.args.with_position or self.args.zenoh_publish:
                self.pending.append(scan)
            else:
                self.side.send_scan(scan, None)
        late, self.windows.late = self.windows.late, 0
        jumps, self.windows.jumps = self.windows.jumps, 0
        if late:
            self.counters.add("late_readings", late)
        if jumps:
            self.counters.add("time_jumps", jumps)

    def resolve(self, final: bool) -> None:
        """Scans waiting for a position: placed, sent without one, or (Zenoh) dropped."""
        now = self.now()
        while self.pending:
            scan = self.pending[0]
            where = self.track.at(scan.t_ns)
            if where is Miss.PENDING and not final and now - scan.t_ns < PENDING_S * 1e9:
                return
            self.pending.popleft()
            fix = where if isinstance(where, Fix) else None
            if fix is None:
                self.counters.add("scans_without_position")
            if self.side.send_scans:
                self.side.send_scan(scan, fix)
            if self.args.zenoh_publish:
                self.publish(scan, fix)

    def publish(self, scan: Scan, fix: Fix | None) -> None:
        if fix is None:
            self.counters.reject("no_position", f"scan at {scan.t_ns} ns: no fix within {PENDING_S} s")
            return
        att = self.side.attitudes.at(scan.t_ns)  # for the estimator's antenna model, as ingest attaches it
        roll, pitch, yaw = wire_degrees(att) if att is not None else (None, None, None)
        for channel, value in enumerate(scan.values):
            if value is None:
                continue
            sample = RssiSample(scan.t_ns, self.vehicle, channel, fix.lat, fix.lon, fix.alt_m, fix.rel_alt_m,
                                round(value, 2), roll, pitch, yaw)
            try:
                self.bus.publish(keys.rssi(self.vehicle, channel), sample)
                self.counters.add("samples_published")
            except Exception as exc:  # a sample the schema refuses is counted, never raised
                self.counters.reject("bad_sample", f"{type(exc).__name__}: {exc}")

    def status(self) -> None:
        msg = ServiceStatus(self.newest_t_ns, self.vehicle, SERVICE, self.instance, self.counters.snapshot(),
                            __version__)
        try:
            self.bus.publish(keys.status(self.vehicle, SERVICE), msg)
        except Exception as exc:
            self.counters.reject("internal_error", f"status: {exc}")

    def finish(self) -> None:
        self.emit(self.windows.flush())
        self.resolve(final=True)
        self.status()

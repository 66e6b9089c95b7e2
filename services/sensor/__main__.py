"""rssiloc sensor: a real receiver on the companion computer -> one RSSI_SCAN per window on MAVLink, and/or
RssiSample on Zenoh.

Sources (one): `--serial DEVICE[,BAUD]` (a microcontroller printing one reading per line, `--line-format` or
`--line-regex`), `--rtl-power -|FILE` (rtl_power CSV, channels by `--channel CH=CENTER:WIDTH`), `--iq -|FILE` (raw
IQ, cu8 as rtl_sdr writes or cf32, with `--sample-rate` and `--center-freq`), `--sdr rtlsdr|soapy` (a live SDR when
its binding is installed). Readings are grouped into `--window-s` windows reduced by `--reduce` (the paper's max).
Consumes (MAVLink on `--mavlink CONN`): the autopilot's HEARTBEAT (system id), SYSTEM_TIME (time),
GLOBAL_POSITION_INT (for `--with-position` and `--zenoh-publish`) and ATTITUDE (for `--zenoh-publish`).
Produces: RSSI_SCAN as component 191 on `--mavlink` (or `--mavlink-out`); with `--zenoh-publish`, RssiSample on
rssiloc/{vehicle}/rssi/{channel}; ServiceStatus on rssiloc/{vehicle}/status/sensor; liveliness
rssiloc/alive/sensor/{instance}. A file input is converted as fast as it reads and the service exits 0 at its end;
standard input that closes ends the service the same way (a FIFO is held open: a restarted writer is read again).
"""

from __future__ import annotations

import argparse
import logging
import re
import select
import threading
import time
from collections import deque
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

from rssiloc import __version__
from rssiloc.schemas import keys
from rssiloc.schemas.messages import ID_PATTERN, T_NS_MAX, RssiSample, ServiceStatus
from rssiloc.services.runtime import mavlink_signing as signing
from rssiloc.services.runtime.arg_types import finite, integer, positive
from rssiloc.services.runtime.bus import Bus
from rssiloc.services.runtime.companion_link import MavlinkSide
from rssiloc.services.runtime.fix_track import Fix, FixTrack, Miss
from rssiloc.services.runtime.mavlink_clock import SourceClock
from rssiloc.services.runtime.service import Ready, add_common_args, default_instance, service_main
from rssiloc.services.sensor import live_sdr
from rssiloc.services.sensor.bands import Band, check_bands, parse_band, parse_hz
from rssiloc.services.sensor.iq import FORMATS, ChannelPower
from rssiloc.services.sensor.lines import LineParser, compile_format, compile_regex
from rssiloc.services.sensor.sources import IqSource, RtlPowerSource, SerialSource, Source
from rssiloc.services.sensor.windows import REDUCERS, Scan, Windower

log = logging.getLogger("rssiloc.sensor")
SERVICE = "sensor"
POLL_S = 0.05  # longest wait for input before windows, heartbeat and status are looked at
PENDING_S = 3.0  # source seconds a scan waits for the fix after it (--with-position, --zenoh-publish)
UNIX_2015_NS = 1_420_070_400 * 10**9  # ingest's earliest valid time
RSSI_RANGE_DB = (-130.0, 0.0)  # what ingest accepts (services/ingest/validate.py): refused here first, and counted
SERIAL_RE = re.compile(r"\A(?P<dev>[^,]+)(?:,(?P<baud>\d+))?\Z")
DEFAULT_BAUD = 115200  # an Arduino sketch's usual Serial.begin
DEFAULT_FORMAT = "{channel},{rssi_dbm}"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rssiloc sensor", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--serial", metavar="DEVICE[,BAUD]",
                     help=f"a serial microcontroller (default baud {DEFAULT_BAUD})")
    src.add_argument("--rtl-power", metavar="-|FILE", help="rtl_power CSV from standard input (-), a FIFO or a file")
    src.add_argument("--iq", metavar="-|FILE", help="raw IQ samples from standard input (-), a FIFO or a file")
    src.add_argument("--sdr", choices=sorted(live_sdr.DRIVERS), help="a live SDR (needs pyrtlsdr or SoapySDR)")
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--line-format", default=None, metavar="TEMPLATE",
                     help=f"serial line template with {{channel}}, {{rssi_dbm}}, {{_}} (default {DEFAULT_FORMAT!r})")
    fmt.add_argument("--line-regex", default=None, metavar="REGEX",
                     help="serial line regular expression with groups (?P<rssi_dbm>...) and optional (?P<channel>...)")
    p.add_argument("--channel", action="append", default=[], metavar="CH=CENTER:WIDTH",
                   help="an SDR channel: index 0..7 = the band CENTER +- WIDTH/2 in Hz, e.g. 0=433.92M:25k (repeat)")
    p.add_argument("--rtl-power-linear", action="store_true", help="rtl_power ran with -L (linear power values)")
    p.add_argument("--iq-format", choices=sorted(FORMATS), default=None,
                   help="cu8 (rtl_sdr) or cf32 (complex64); default from the file name (.cf32/.cfile/.fc32: cf32), "
                        "else cu8")
    p.add_argument("--sample-rate", default="2.4M", metavar="HZ", help="IQ/SDR sample rate (default 2.4M)")
    p.add_argument("--center-freq", default=None, metavar="HZ", help="IQ/SDR centre frequency, e.g. 433.92M")
    p.add_argument("--fft-size", type=integer(16, 1 << 16), default=1024, help="FFT length (default 1024)")
    p.add_argument("--integrate-s", type=positive(60.0), default=0.1,
                   help="IQ/SDR: seconds of FFTs averaged into one reading (default 0.1: ten per 1 s window)")
    p.add_argument("--start-time", metavar="ISO8601", default=None,
                   help="IQ file: UNIX time of its first sample (default: the file's mtime less its duration)")
    p.add_argument("--sdr-gain-db", type=finite(-10.0, 100.0), default=None, help="live SDR gain (default auto)")
    p.add_argument("--gain-offset-db", type=finite(-300.0, 300.0), default=0.0,
                   help="dB added to every reading: turns an SDR's dBFS into dBm once measured (default 0)")
    p.add_argument("--window-s", type=positive(3600.0), default=1.0, help="window length, s (default 1)")
    p.add_argument("--reduce", choices=sorted(REDUCERS), default="max",
                   help="each channel's readings in a window -> one value (default max: the paper's)")
    p.add_argument("--grace-s", type=finite(0.0, 60.0), default=0.2,
                   help="a window closes this long after its end (late readings in a pipe; default 0.2)")
    p.add_argument("--mavlink", metavar="CONN", default=None,
                   help="the autopilot's MAVLink (a router endpoint: udpin:/udpout:/tcp:HOST:PORT, DEVICE,BAUD): "
                        "heard for time and positions; RSSI_SCAN goes out on it unless --zenoh-publish")
    p.add_argument("--mavlink-out", metavar="CONN", default=None,
                   help="send RSSI_SCAN here instead (e.g. udpout:127.0.0.1:14550, ingest on this host)")
    p.add_argument("--system-id", type=integer(1, 255), default=None,
                   help="the autopilot's MAVLink system id (default: from its HEARTBEAT; 1 until heard)")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="sign every frame with this MAVLink 2 secret (ingest's --signing-key file: 32 raw bytes, 64 "
                        "hex digits, or a passphrase)")
    p.add_argument("--with-position", action="store_true",
                   help="fill RSSI_SCAN's position from the autopilot's GLOBAL_POSITION_INT (default: INT32_MAX, "
                        "ingest interpolates)")
    p.add_argument("--zenoh-publish", action="store_true",
                   help="publish RssiSample on Zenoh (positions from --mavlink's GLOBAL_POSITION_INT) instead of "
                        "sending RSSI_SCAN")
    p.add_argument("--no-stream-requests", action="store_true",
                   help="never ask the autopilot for GLOBAL_POSITION_INT, ATTITUDE and SYSTEM_TIME rates (another "
                        "program owns them); by default they are requested while missing, as ingest does")
    p.add_argument("--vehicle", default=None, help="vehicle id in the keys (default v{system id}, as ingest)")
    p.add_argument("--status-period-s", type=positive(3600.0), default=1.0, help="status period, s (default 1)")
    add_common_args(p)
    return p


def serial_spec(text: str) -> tuple[str, int]:
    m = SERIAL_RE.match(text)
    if m is None:
        raise ValueError(f"--serial {text!r}: expected DEVICE[,BAUD], e.g. /dev/ttyUSB0,115200")
    baud = int(m.group("baud")) if m.group("baud") else DEFAULT_BAUD
    if not 50 <= baud <= 12_000_000:
        raise ValueError(f"--serial {text!r}: baud {baud} is not in 50..12000000")
    return m.group("dev"), baud


def iq_format(args: argparse.Namespace) -> str:
    if args.iq_format:
        return str(args.iq_format)
    name = (args.iq or "").lower()
    return "cf32" if name.endswith((".cf32", ".cfile", ".fc32", ".complex64")) else "cu8"


def start_ns(text: str) -> int:
    try:
        dt = datetime.fromisoformat(text)
    except ValueError:
        raise ValueError(f"bad --start-time {text!r}: expected ISO 8601, e.g. 2024-05-01T09:00:00Z") from None
    return round(dt.timestamp() * 1e9)


def bands_of(args: argparse.Namespace) -> list[Band]:
    bands = [parse_band(t) for t in args.channel]
    check_bands(bands)
    return bands


def channel_power(args: argparse.Namespace, bands: list[Band]) -> ChannelPower:
    fs = parse_hz(args.sample_rate)
    if fs <= 0:
        raise ValueError("--sample-rate must be > 0")
    if args.center_freq is None:
        raise ValueError("--center-freq is required with --iq and --sdr")
    blocks = max(1, round(args.integrate_s * fs / args.fft_size))
    power = ChannelPower(fs, parse_hz(args.center_freq), bands, args.fft_size, blocks)
    lo, hi = power.span()
    for b in bands:
        if b.low_hz < lo or b.high_hz > hi:
            raise ValueError(f"--channel {b.channel}: {b.low_hz:.0f}..{b.high_hz:.0f} Hz is outside the captured "
                             f"{lo:.0f}..{hi:.0f} Hz")
    return power


def check(args: argparse.Namespace) -> None:
    """Every flag, before the session opens (ValueError: one line, exit 2)."""
    if args.vehicle is not None and (not re.fullmatch(ID_PATTERN, args.vehicle)
                                     or args.vehicle in keys.RESERVED_VEHICLE_IDS):
        raise ValueError(f"--vehicle {args.vehicle!r}: 1-64 of A-Z a-z 0-9 _ -, not 'alive'")
    if args.mavlink is None:
        raise ValueError("--mavlink CONN is required: the autopilot's link (its time; RSSI_SCAN out or, with "
                         "--zenoh-publish, the positions)")
    if args.serial is not None:
        serial_spec(args.serial)
        if args.channel:
            raise ValueError("--channel is for SDR sources; a serial line names its own channel")
        if args.line_regex is not None:
            compile_regex(args.line_regex)
        else:
            compile_format(args.line_format or DEFAULT_FORMAT)
    else:
        if args.line_format is not None or args.line_regex is not None:
            raise ValueError("--line-format/--line-regex are for --serial")
        if not bands_of(args):
            raise ValueError("give at least one --channel CH=CENTER:WIDTH for an SDR source")
    if args.iq is not None or args.sdr is not None:
        channel_power(args, bands_of(args))
    if args.sdr is not None and not live_sdr.available(args.sdr):
        raise ValueError(f"--sdr {args.sdr}: the Python module {live_sdr.DRIVERS[args.sdr]!r} is not installed")
    for flag in ("rtl_power", "iq"):
        path = getattr(args, flag)
        if path not in (None, "-") and not Path(path).exists():
            raise ValueError(f"--{flag.replace('_', '-')} {path}: no such file")
    if args.start_time is not None:
        start_ns(args.start_time)
    if args.signing_key is not None:
        try:
            signing.load_key(args.signing_key)
        except (OSError, ValueError) as exc:
            raise ValueError(f"--signing-key {args.signing_key}: {getattr(exc, 'strerror', None) or exc}") from None


def make_source(args: argparse.Namespace, bus: Bus) -> Source:
    counters = bus.counters
    if args.serial is not None:
        dev, baud = serial_spec(args.serial)
        rx = compile_regex(args.line_regex) if args.line_regex else compile_format(args.line_format or DEFAULT_FORMAT)
        return SerialSource(dev, baud, LineParser(rx), counters)
    bands = bands_of(args)
    if args.rtl_power is not None:
        return RtlPowerSource(args.rtl_power, bands, counters, args.rtl_power_linear)
    power = channel_power(args, bands)
    if args.iq is not None:
        return IqSource(args.iq, iq_format(args), power, counters,
                        start_ns(args.start_time) if args.start_time else None)
    return live_sdr.LiveSdrSource(args.sdr, power, args.sdr_gain_db, counters)


def unit_of(args: argparse.Namespace) -> str:
    """What the readings are: the microcontroller reports dBm; an SDR dBFS, dBm only once an offset is given."""
    if args.serial is not None:
        return "dBm"
    return "dBFS" if args.gain_offset_db == 0.0 else "dBm (dBFS + --gain-offset-db)"


class Sensor:
    """The service's state between the source and the outputs (thin: the logic lives in the modules)."""

    def __init__(self, bus: Bus, args: argparse.Namespace, source: Source, side: MavlinkSide,
                 clock: SourceClock, track: FixTrack) -> None:
        self.bus, self.args, self.source, self.side, self.clock, self.track = bus, args, source, side, clock, track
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
        roll, pitch, yaw = att if att is not None else (None, None, None)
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


def wait_for_input(sensor: Sensor, stop: threading.Event) -> None:
    fds = [fd for fd in (sensor.source.fileno(), sensor.side.fileno()) if fd is not None]
    if not sensor.source.live:
        return  # a file: read on at once
    if fds:
        try:
            select.select(fds, [], [], POLL_S)
        except (OSError, ValueError):  # a descriptor closed under us (a port that went away): poll will see it
            stop.wait(POLL_S)
    else:
        stop.wait(POLL_S)


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    clock, track = SourceClock(), FixTrack()
    try:
        source = make_source(args, bus)
    except (OSError, ValueError) as exc:
        log.error("cannot open the source: %s", exc)
        return 2
    try:
        side = MavlinkSide(args.mavlink, args.mavlink_out, args.system_id, bus.counters, clock, track,
                           send_scans=not args.zenoh_publish,
                           secret=signing.load_key(args.signing_key) if args.signing_key else None,
                           request_streams=not args.no_stream_requests)
    except Exception as exc:  # pymavlink raises many kinds for a bad or busy connection
        source.close()
        log.error("cannot open --mavlink %s: %s", args.mavlink, exc)
        return 2
    unit = unit_of(args)
    bus.counters.add("unit_dbfs" if unit == "dBFS" else "unit_dbm")  # the status says what the numbers are
    log.info("reading %s (%s), windows of %g s (%s) -> %s%s", args.serial or args.rtl_power or args.iq or args.sdr,
             unit, args.window_s, args.reduce, "Zenoh" if args.zenoh_publish else "RSSI_SCAN",
             f" and RSSI_SCAN on {args.mavlink_out}" if args.zenoh_publish and args.mavlink_out else "")
    sensor = Sensor(bus, args, source, side, clock, track)
    ready()
    next_status = time.monotonic() + args.status_period_s
    try:
        while not stop.is_set():
            wait_for_input(sensor, stop)
            try:
                more = sensor.step()
            except Exception as exc:  # nothing a source reads stops the service: counted, logged, on
                bus.counters.reject("internal_error", f"{type(exc).__name__}: {exc}")
                stop.wait(POLL_S)
                continue
            if not more:
                log.info("end of input")
                break
            if time.monotonic() >= next_status:
                next_status = time.monotonic() + args.status_period_s
                sensor.status()
    finally:
        sensor.finish()
        source.close()
        side.close()
        log.info("counters at exit: %s", dict(sorted(bus.counters.snapshot().items())))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(SERVICE, build_parser(), run, argv, check)


if __name__ == "__main__":
    raise SystemExit(main())

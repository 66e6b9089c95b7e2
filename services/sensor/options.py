"""The sensor's flags: their arguments, their checks (before any session opens) and what they name (the source, the
band plan, the IQ front end, the MAVLink side)."""

from __future__ import annotations

import argparse
import re
from datetime import datetime
from pathlib import Path

from rssiloc.schemas import keys
from rssiloc.schemas.messages import ID_PATTERN
from rssiloc.services.runtime.bus.arg_types import finite, integer, positive
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.mavlink import signing
from rssiloc.services.runtime.mavlink.companion_link import SideConfig
from rssiloc.services.sensor import live_sdr
from rssiloc.services.sensor.bands import Band, check_bands, parse_band, parse_hz
from rssiloc.services.sensor.iq import FORMATS, ChannelPower
from rssiloc.services.sensor.lines import LineParser, compile_format, compile_regex
from rssiloc.services.sensor.sources import IqSource, RtlPowerSource, SerialSource, Source
from rssiloc.services.sensor.windows import REDUCERS

SERIAL_RE = re.compile(r"\A(?P<dev>[^,]+)(?:,(?P<baud>\d+))?\Z")
DEFAULT_BAUD = 115200  # an Arduino sketch's usual Serial.begin
DEFAULT_FORMAT = "{channel},{rssi_dbm}"


def add_source_args(p: argparse.ArgumentParser) -> None:
    """The receiver: one source, and how its input reads."""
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


def add_window_args(p: argparse.ArgumentParser) -> None:
    """Readings -> windows: the offset to dBm, the window and its reduction."""
    p.add_argument("--gain-offset-db", type=finite(-300.0, 300.0), default=0.0,
                   help="dB added to every reading: turns an SDR's dBFS into dBm once measured (default 0)")
    p.add_argument("--window-s", type=positive(3600.0), default=1.0, help="window length, s (default 1)")
    p.add_argument("--reduce", choices=sorted(REDUCERS), default="max",
                   help="each channel's readings in a window -> one value (default max: the paper's)")
    p.add_argument("--grace-s", type=finite(0.0, 60.0), default=0.2,
                   help="a window closes this long after its end (late readings in a pipe; default 0.2)")


def add_output_args(p: argparse.ArgumentParser) -> None:
    """The autopilot's link and what goes out: RSSI_SCAN, RssiSample, the status."""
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
    p.add_argument("--csv-log", metavar="FILE", default=None,
                   help="also write each window as CSV rows (time_utc, channel, rssi_dbm) to FILE, a new file (an "
                        "existing one is never overwritten): `rssiloc join` reads it beside a .bin/.ulg/.tlog")
    p.add_argument("--vehicle", default=None, help="vehicle id in the keys (default v{system id}, as ingest)")
    p.add_argument("--status-period-s", type=positive(3600.0), default=1.0, help="status period, s (default 1)")


def serial_spec(text: str) -> tuple[str, int]:
    """--serial DEVICE[,BAUD] -> (device, baud in bit/s)."""
    m = SERIAL_RE.match(text)
    if m is None:
        raise ValueError(f"--serial {text!r}: expected DEVICE[,BAUD], e.g. /dev/ttyUSB0,115200")
    baud = int(m.group("baud")) if m.group("baud") else DEFAULT_BAUD
    if not 50 <= baud <= 12_000_000:
        raise ValueError(f"--serial {text!r}: baud {baud} is not in 50..12000000")
    return m.group("dev"), baud


def iq_format(args: argparse.Namespace) -> str:
    """The IQ sample format: --iq-format, else from the file's name."""
    if args.iq_format:
        return str(args.iq_format)
    name = (args.iq or "").lower()
    return "cf32" if name.endswith((".cf32", ".cfile", ".fc32", ".complex64")) else "cu8"


def start_ns(text: str) -> int:
    """--start-time ISO 8601 -> UNIX ns."""
    try:
        dt = datetime.fromisoformat(text)
    except ValueError:
        raise ValueError(f"bad --start-time {text!r}: expected ISO 8601, e.g. 2024-05-01T09:00:00Z") from None
    return round(dt.timestamp() * 1e9)


def bands_of(args: argparse.Namespace) -> list[Band]:
    """The --channel bands, checked against each other."""
    bands = [parse_band(t) for t in args.channel]
    check_bands(bands)
    return bands


def channel_power(args: argparse.Namespace, bands: list[Band]) -> ChannelPower:
    """The IQ front end (sample rate, centre, FFT) for `bands`, each of which must lie in the captured span."""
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
    if args.csv_log is not None:
        log_path = Path(args.csv_log)
        if log_path.exists():
            raise ValueError(f"--csv-log {log_path}: exists; refusing to overwrite it (give a new file)")
        if not log_path.parent.is_dir():
            raise ValueError(f"--csv-log {log_path}: no such directory {str(log_path.parent)!r}")
    if args.signing_key is not None:
        try:
            signing.load_key(args.signing_key)
        except (OSError, ValueError) as exc:
            raise ValueError(f"--signing-key {args.signing_key}: {getattr(exc, 'strerror', None) or exc}") from None


def make_source(args: argparse.Namespace, bus: Bus) -> Source:
    """The one source the flags name, counting on the bus's counters."""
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


def side_config(args: argparse.Namespace) -> SideConfig:
    """The MAVLink side the flags describe (reads the --signing-key file)."""
    return SideConfig(conn=args.mavlink, out_conn=args.mavlink_out, sysid=args.system_id,
                      send_scans=not args.zenoh_publish,
                      secret=signing.load_key(args.signing_key) if args.signing_key else None,
                      request_streams=not args.no_stream_requests)

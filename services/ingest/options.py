"""The ingest flags: their types, their argument groups, and their checks before any session opens. The checks
also load the command envelope and the command key into the parsed arguments."""

from __future__ import annotations

import argparse
import math
import re
import socket

from rssiloc.schemas import keys
from rssiloc.schemas.messages import ID_PATTERN
from rssiloc.services.ingest import commands, gate, goto
from rssiloc.services.ingest.decoder import DEFAULT_POSITION_RATE_HZ
from rssiloc.services.ingest.gate import Envelope
from rssiloc.services.ingest.gcs_sender import MODES
from rssiloc.services.ingest.packer import GCS_COMPID, GCS_SYSID
from rssiloc.services.ingest.sources import check_conn
from rssiloc.services.runtime.airframes import AIRFRAMES
from rssiloc.services.runtime.bus.arg_types import finite, integer, positive
from rssiloc.services.runtime.fleet import command_auth
from rssiloc.services.runtime.geo.fence import FenceError, load_fence
from rssiloc.services.runtime.mavlink.signing_key import load_key

DEFAULT_CACHE = keys.RSSI_CACHE  # the registry's rssi depth: a restarted estimator recovers the flight so far


def mavlink_ids(text: str) -> tuple[int, int]:
    """SYSID:COMPID, each 1..255."""
    sysid, _, compid = text.partition(":")
    try:
        ids = (int(sysid), int(compid))
    except ValueError:
        ids = (0, 0)
    if not all(1 <= i <= 255 for i in ids):
        raise argparse.ArgumentTypeError(f"invalid MAVLink ids {text!r}: expected SYSID:COMPID, each 1..255")
    return ids


def ipv4_address(text: str) -> tuple[str, int]:
    """IP:PORT, the way a UDP datagram's sender reads (an IPv4 address, a port 1..65535)."""
    host, _, port = text.rpartition(":")
    try:
        socket.inet_aton(host)
        ok = host.count(".") == 3 and port.isdigit() and 1 <= int(port) <= 65535
    except OSError:
        ok = False
    if not ok:
        raise argparse.ArgumentTypeError(f"invalid address {text!r}: expected IPv4:PORT, e.g. 127.0.0.1:14555")
    return host, int(port)


def vehicle_id(text: str) -> str:
    if not re.fullmatch(ID_PATTERN, text) or text in keys.RESERVED_VEHICLE_IDS:
        raise argparse.ArgumentTypeError(f"invalid vehicle id {text!r}: 1-64 of A-Z a-z 0-9 _ -, not 'alive'")
    return text


def add_link_args(p: argparse.ArgumentParser) -> None:
    """The MAVLink input and what ingest publishes from it."""
    p.add_argument("--mavlink", default="udpin:127.0.0.1:14550", metavar="CONN",
                   help="udpin:/udpout:/tcp:/tcpin:HOST:PORT, DEVICE[,BAUD] or FILE.tlog (default: %(default)s, "
                        "loopback only: to hear a radio or another host, give its address explicitly, e.g. "
                        "udpin:0.0.0.0:14550)")
    p.add_argument("--vehicle", type=vehicle_id, default=None,
                   help="vehicle id in the keys (default: v{MAVLink system id} of each system heard)")
    p.add_argument("--rate", choices=("asfast", "realtime"), default="asfast",
                   help="for a .tlog input: as fast as possible, or at the recorded pace (default: %(default)s)")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing secret (32 raw bytes, 64 hex digits, or a passphrase); with it, unsigned "
                        "or wrongly signed RSSI_SCAN, GLOBAL_POSITION_INT, ATTITUDE and SYSTEM_TIME frames are "
                        "rejected")
    p.add_argument("--cache", type=int, default=DEFAULT_CACHE,
                   help="samples kept per key for late joiners and recovery (default: %(default)s)")
    p.add_argument("--position-rate-hz", type=float, default=DEFAULT_POSITION_RATE_HZ,
                   help="most VehiclePosition messages per second per vehicle, 0 = all (default: %(default)s)")
    p.add_argument("--status-period-s", type=float, default=1.0,
                   help="wall-time period of the status message (default: %(default)s)")
    p.add_argument("--no-stream-requests", action="store_true",
                   help="never ask the autopilot for message rates (another program owns them); by default ingest "
                        "asks for GLOBAL_POSITION_INT, ATTITUDE and SYSTEM_TIME while they do not arrive "
                        "(SET_MESSAGE_INTERVAL, else REQUEST_DATA_STREAM; services/runtime/mavlink/stream_requests.py)")


def add_gcs_report_args(p: argparse.ArgumentParser) -> None:
    """The estimate sent back on the link for the ground station."""
    g = p.add_argument_group("the estimate on the ground station (services/ingest/gcs_report.py)")
    g.add_argument("--gcs-report", choices=MODES, default="statustext",
                   help="send each estimate back on the link for stock ground stations: statustext (a console "
                        "line, at most one per channel every 5 s of source time; the default), marker (also an "
                        "ADSB_VEHICLE map marker per channel: an autopilot with ADS-B avoidance enabled, e.g. "
                        "ArduPilot AVD_ENABLE=1, may avoid it), off (a live link only)")
    g.add_argument("--gcs-report-site", default=None, metavar="SITE",
                   help="only this estimator site's estimates (default: every site's)")


def add_command_args(p: argparse.ArgumentParser) -> None:
    """Commands to the autopilot: whether, how, from which ids, to which address."""
    c = p.add_argument_group("commands (only with --accept-commands)")
    c.add_argument("--accept-commands", action="store_true",
                   help="send each GuidanceCommand of rssiloc/{vehicle}/guidance/command to the vehicle's autopilot "
                        "on this link, and publish its answer on rssiloc/{vehicle}/guidance/ack (a live link only; "
                        "without it ingest never sends a command)")
    c.add_argument("--goto-style", choices=goto.STYLES, default=goto.MISSION_ITEM,
                   help="mission-item: MISSION_ITEM_INT current=2 (ArduPilot's guided go-to); reposition: COMMAND_INT "
                        "MAV_CMD_DO_REPOSITION (PX4) (default: %(default)s)")
    c.add_argument("--command-source", type=mavlink_ids, default=(GCS_SYSID, GCS_COMPID), metavar="SYSID:COMPID",
                   help="MAVLink system and component ids the commands are sent from (default: 255:190, a ground "
                        "station; onboard, give the companion its own component, e.g. 255:191)")
    c.add_argument("--command-ack-timeout-s", type=float, default=commands.ACK_TIMEOUT_S,
                   help="monotonic seconds to wait for the autopilot's answer before the ack says timeout "
                        "(default: %(default)s)")
    c.add_argument("--command-max-age-s", type=float, default=commands.MAX_AGE_S,
                   help="a command older than this (its t_ns against the vehicle's newest source time) is refused "
                        "(default: %(default)s)")
    c.add_argument("--autopilot-address", type=ipv4_address, default=None, metavar="IP:PORT",
                   help="UDP: the autopilot's address: its heartbeats and answers count only from there, and commands "
                        "go there (default: the address its first HEARTBEAT came from; pinning.py)")
    c.add_argument("--autopilot-may-move", action="store_true",
                   help="UDP: a heartbeat of the autopilot from another address moves where commands go (a signed "
                        "link, --signing-key, allows that anyway; without either, such heartbeats are dropped)")


def add_envelope_args(p: argparse.ArgumentParser) -> None:
    """The envelope and the key every command is checked against."""
    e = p.add_argument_group("the envelope ingest enforces on every command (--fence, --alt-min-m, --alt-max-m "
                             "required with --accept-commands; gate.py)")
    e.add_argument("--fence", default=None, metavar="FILE.geojson",
                   help="the geofence the planner reads (GeoJSON; no-go zones as holes or features with properties "
                        "{\"rssiloc\": \"no-go\"}): target, loiter circle and the path from the newest fix inside it")
    e.add_argument("--alt-min-m", type=finite(-1000.0, 5000.0), default=None, metavar="M",
                   help="lowest target altitude, m above home")
    e.add_argument("--alt-max-m", type=finite(-1000.0, 5000.0), default=None, metavar="M",
                   help="highest target altitude, m above home")
    e.add_argument("--airframe", choices=sorted(AIRFRAMES), default=None,
                   help="the speed and turn limits (default: by the autopilot's MAV_TYPE: fixed-wing for a plane or "
                        "a VTOL, else multirotor)")
    e.add_argument("--command-key", default=None, metavar="FILE",
                   help="the key the planner signs commands with (its --command-key; 32 raw bytes, 64 hex digits, or "
                        "a passphrase): a command without its valid HMAC-SHA256 authenticator is refused")
    e.add_argument("--insecure-commands", action="store_true",
                   help="take unsigned commands from anyone on the bus (tests and demos only): without "
                        "--command-key, --accept-commands needs this")
    e.add_argument("--command-rate-hz", type=positive(1000.0), default=gate.DEFAULT_RATE_HZ, metavar="HZ",
                   help="most commands per second of the vehicle's source time (default: %(default)s)")
    e.add_argument("--command-burst", type=integer(1, 1000), default=gate.DEFAULT_BURST, metavar="N",
                   help="commands at once above the rate (default: %(default)s)")


def check(args: argparse.Namespace) -> None:
    """The flags, before any session opens or file is touched (service_main exits 2 with the message)."""
    check_conn(args.mavlink)
    if args.cache < 1:
        raise ValueError(f"--cache {args.cache}: must be >= 1")
    if not (math.isfinite(args.position_rate_hz) and args.position_rate_hz >= 0):
        raise ValueError(f"--position-rate-hz {args.position_rate_hz}: must be finite and >= 0")
    if not (math.isfinite(args.status_period_s) and args.status_period_s > 0):
        raise ValueError(f"--status-period-s {args.status_period_s}: must be finite and > 0")
    if args.accept_commands and args.mavlink.lower().endswith(".tlog"):
        raise ValueError(f"--accept-commands: {args.mavlink} is a recording, not a link to an autopilot: nothing "
                         f"can be commanded through it")
    for flag in ("command_ack_timeout_s", "command_max_age_s"):
        value = getattr(args, flag)
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"--{flag.replace('_', '-')} {value}: must be finite and > 0")
    check_commands(args)
    if args.signing_key is not None:
        try:
            load_key(args.signing_key)
        except (OSError, ValueError) as exc:
            raise ValueError(f"--signing-key {args.signing_key}: {getattr(exc, 'strerror', None) or exc}") from None


ENVELOPE_FLAGS = ("fence", "alt_min_m", "alt_max_m")


def check_commands(args: argparse.Namespace) -> None:
    """--accept-commands needs the envelope and a command key (or --insecure-commands), and their flags need
    --accept-commands; loads the fence into args.envelope (None without --accept-commands) and the key into
    args.command_secret."""
    args.envelope = None
    given = [f for f in (*ENVELOPE_FLAGS, "airframe", "command_key", "autopilot_address")
             if getattr(args, f) is not None]
    given += [f for f in ("insecure_commands", "autopilot_may_move") if getattr(args, f)]
    if not args.accept_commands:
        if given:
            raise ValueError(f"--{given[0].replace('_', '-')}: only with --accept-commands (the envelope of the "
                             f"commands ingest sends)")
        return
    if (args.autopilot_address or args.autopilot_may_move) and not args.mavlink.startswith(("udp:", "udpin:",
                                                                                               "udpout:")):
        flag = "--autopilot-address" if args.autopilot_address else "--autopilot-may-move"
        raise ValueError(f"{flag}: only on a UDP link (a stream has one peer, and no address to pin)")
    for flag in ENVELOPE_FLAGS:
        if getattr(args, flag) is None:
            raise ValueError(f"--accept-commands needs --{flag.replace('_', '-')}: ingest checks every command "
                             f"against the fence file and altitude band itself (give the planner's)")
    if args.command_key is None and not args.insecure_commands:
        raise ValueError("--accept-commands needs --command-key FILE (the planner's: only it may command), or "
                         "--insecure-commands to take unsigned commands from anyone on the bus")
    if args.command_key is not None and args.insecure_commands:
        raise ValueError("--insecure-commands: not with --command-key (which refuses unsigned commands)")
    args.command_secret = command_auth.load_command_key(args.command_key)
    if args.alt_min_m > args.alt_max_m:
        raise ValueError(f"--alt-min-m {args.alt_min_m:g} is above --alt-max-m {args.alt_max_m:g}")
    try:
        fence = load_fence(args.fence)
    except FenceError as exc:
        raise ValueError(f"--fence: {exc}") from None
    args.envelope = Envelope(fence, args.alt_min_m, args.alt_max_m,
                             AIRFRAMES[args.airframe] if args.airframe else None)

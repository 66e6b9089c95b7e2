"""rssiloc ingest: MAVLink from the aircraft -> RSSI samples and positions on Zenoh.

Consumes: MAVLink (RSSI_SCAN, GLOBAL_POSITION_INT, SYSTEM_TIME, ATTITUDE, HEARTBEAT) from `--mavlink CONN`:
udpin:/udp:/udpout:HOST:PORT, tcp:/tcpin:HOST:PORT, a serial DEVICE[,BAUD], or a .tlog file (`--rate
asfast|realtime`).
Produces: RssiSample on rssiloc/{vehicle}/rssi/{channel} (an AdvancedPublisher with a cache of `--cache` samples
per key), VehiclePosition on rssiloc/{vehicle}/position (plain, at map rate), AutopilotState on
rssiloc/{vehicle}/autopilot (each autopilot HEARTBEAT), ServiceStatus (the counters) on
rssiloc/{vehicle}/status/ingest every `--status-period-s` of wall time and once at exit: each vehicle's status has
that vehicle's own counters, plus the counters of the link that belong to no vehicle (framing, CRC, signing, other
systems), prefixed `link_`.

With `--accept-commands` (a live link only) it also sends each GuidanceCommand of rssiloc/{vehicle}/guidance/command
to the vehicle's autopilot on the same link and publishes the answer as a GuidanceAck on
rssiloc/{vehicle}/guidance/ack (commander.py, commands.py, goto.py), each command checked first against the
envelope of `--fence`, `--alt-min-m`/`--alt-max-m` and the airframe (gate.py: what fails is never sent and its ack
says why); without it, ingest never subscribes commands and
never sends a command (the only frame it ever writes is udpout:'s GCS HEARTBEAT, which tells the remote where to send).

Live inputs run until SIGINT/SIGTERM; a .tlog input is a one-shot conversion that exits 0 at the end of the file.
Nothing in the input can stop the service: every rejected byte, frame and value is counted by reason and logged.
"""

from __future__ import annotations

import argparse
import logging
import math
import re
import socket
import threading
import time
from collections import Counter
from collections.abc import Sequence
from typing import Any

from rssiloc import __version__
from rssiloc.schemas import keys
from rssiloc.schemas.messages import ID_PATTERN, AutopilotState, Estimate, ServiceStatus
from rssiloc.services.ingest import commands, gate, goto
from rssiloc.services.ingest.autopilot import is_autopilot
from rssiloc.services.ingest.commander import Commander
from rssiloc.services.ingest.commands import CommandBook
from rssiloc.services.ingest.decoder import DEFAULT_POSITION_RATE_HZ, Decoder, Output
from rssiloc.services.ingest.gate import Envelope, Gate
from rssiloc.services.ingest.gcs_sender import MODES, GcsSender, LockedWriter
from rssiloc.services.ingest.packer import Packer
from rssiloc.services.ingest.pinning import AddressPins
from rssiloc.services.ingest.reader import MessageReader
from rssiloc.services.ingest.signing import SignatureChecker
from rssiloc.services.ingest.sources import check_conn, open_source
from rssiloc.services.runtime import command_auth, mavlink_dialect
from rssiloc.services.runtime.airframes import AIRFRAMES
from rssiloc.services.runtime.arg_types import finite, integer, positive
from rssiloc.services.runtime.bus import Bus
from rssiloc.services.runtime.counters import Counters
from rssiloc.services.runtime.fence import FenceError, load_fence
from rssiloc.services.runtime.service import Ready, add_common_args, default_instance, service_main
from rssiloc.services.runtime.signing_key import load_key
from rssiloc.services.runtime.stream_requests import StreamRequests

log = logging.getLogger("rssiloc.ingest")

SERVICE = "ingest"
DEFAULT_CACHE = keys.RSSI_CACHE  # the registry's rssi depth: a restarted estimator recovers the flight so far
POLL_S = 0.2  # longest wait for input before the loop looks at the stop flag and the status clock
NO_VEHICLE_YET = "unknown"  # status key before any vehicle has been heard (and no --vehicle given)
GCS_SYSID, GCS_COMPID = 255, 190  # the ids a ground station uses (MAV_COMP_ID_MISSIONPLANNER)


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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rssiloc ingest", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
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
                        "(SET_MESSAGE_INTERVAL, else REQUEST_DATA_STREAM; services/runtime/stream_requests.py)")
    g = p.add_argument_group("the estimate on the ground station (services/ingest/gcs_report.py)")
    g.add_argument("--gcs-report", choices=MODES, default="statustext",
                   help="send each estimate back on the link for stock ground stations: statustext (a console "
                        "line, at most one per channel every 5 s of source time; the default), marker (also an "
                        "ADSB_VEHICLE map marker per channel: an autopilot with ADS-B avoidance enabled, e.g. "
                        "ArduPilot AVD_ENABLE=1, may avoid it), off (a live link only)")
    g.add_argument("--gcs-report-site", default=None, metavar="SITE",
                   help="only this estimator site's estimates (default: every site's)")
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
    add_common_args(p)
    return p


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


def _gcs_heartbeat() -> bytes:
    mod = mavlink_dialect.load()
    mav = mod.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
    return bytes(mav.heartbeat_encode(mod.MAV_TYPE_GCS, mod.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav))


class Publisher:
    """Publishes decoder outputs and the status on the bus."""

    def __init__(self, bus: Bus, cache: int, instance: str, fixed_vehicle: str | None) -> None:
        self.bus = bus
        bus.set_cache("rssi", cache)  # --cache: the registry's rssi row, deeper or shallower on this bus
        self.instance = instance
        self.fixed_vehicle = fixed_vehicle

    def outputs(self, outs: list[Output]) -> None:
        """Samples and positions, each validated by the bus's encode like every message (the decoder's own checks
        are stricter than the schema's: a property test proves every decoder output passes the schema)."""
        for key, msg in outs:
            self.bus.publish(key, msg)

    def status(self, decoder: Decoder, commander: Commander | None = None,
               extra: dict[str, int] | None = None) -> None:
        link: Counter[str] = Counter()
        shared = list(commander.shared_counters().items()) if commander is not None else []
        for name, n in list(self.bus.counters.snapshot().items()) + list(decoder.shared.items()) + shared:
            link[name if name.startswith("link_") else f"link_{name}"] += n
        vids = decoder.vehicle_ids
        if commander is not None:
            vids += [vid for vid in commander.vehicle_ids if vid not in vids]
        for vid in vids or [self.fixed_vehicle or NO_VEHICLE_YET]:
            own = commander.counters(vid) if commander is not None else {}
            counters = {**link, **decoder.vehicle_counters(vid), **own, **(extra or {})}
            msg = ServiceStatus(decoder.newest_t_ns, vid, SERVICE, self.instance, counters, __version__)
            self.bus.publish(keys.status(vid, SERVICE), msg)


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    counters = bus.counters  # the link's: framing, CRC, signing; the decoder counts per vehicle
    try:
        secret = load_key(args.signing_key) if args.signing_key else None
        checker = SignatureChecker(secret) if secret is not None else None
    except (OSError, ValueError) as exc:
        log.error("signing key: %s", exc)
        return 2
    decoder = Decoder(Counters(log), args.vehicle, args.position_rate_hz)
    reader = MessageReader(counters, checker)
    is_file = args.mavlink.lower().endswith(".tlog")

    def on_error(detail: str) -> None:
        if is_file:
            counters.reject("garbage", detail)
        else:
            counters.add("link_errors")
            log.warning("link: %s", detail)

    try:
        source = open_source(args.mavlink, args.rate, on_error, heartbeat=_gcs_heartbeat)
    except (OSError, ValueError) as exc:
        log.error("cannot open %s: %s", args.mavlink, exc)
        return 2
    pub = Publisher(bus, args.cache, args.instance or default_instance(), args.vehicle)
    # the commander, the stream requests and the ground-station report share the link (a .tlog is read only)
    write = LockedWriter(getattr(source, "write", None) or read_only)
    streams = StreamRequests(enabled=not (args.no_stream_requests or is_file))
    packer = Packer(args.command_source, secret)  # ingest's own frames, signed on a signed link
    autopilot_at: dict[int, Any] = {}  # sysid -> where its heartbeat came from (a UDP link's peer)
    gcs = None
    if args.gcs_report != "off" and not is_file:
        gcs = GcsSender(write, args.gcs_report, args.gcs_report_site, packer, counters)
        bus.subscribe(keys.estimate_all(args.vehicle or "*"), Estimate, gcs.on_estimate)
        log.info("estimates to the ground station: %s", args.gcs_report)
    log.info("reading %s%s", args.mavlink, " (signed frames required)" if checker else "")
    commander = None
    if args.accept_commands:
        gate_ = Gate(args.envelope, args.command_rate_hz, args.command_burst, args.command_max_age_s,
                     args.command_secret)
        book = CommandBook(args.goto_style, args.command_source, args.command_ack_timeout_s, args.command_max_age_s,
                           gate=gate_, fix_of=decoder.fixes.get)
        commander = Commander(bus, write, decoder.clocks.get, book, args.command_source, secret, packer)
        commander.start()
        if args.vehicle:
            commander.watch([args.vehicle])
        log.info("commands: on (%s from %d:%d, ack timeout %g s, max age %g s%s); envelope: fence %s, %g-%g m above "
                 "home, %s, at most %g/s (burst %d), %s", args.goto_style, *args.command_source,
                 args.command_ack_timeout_s, args.command_max_age_s, ", signed" if checker else "", args.fence,
                 args.alt_min_m, args.alt_max_m, args.airframe or "airframe by MAV_TYPE", args.command_rate_hz,
                 args.command_burst, "signed by the planner's key" if args.command_secret else
                 "UNSIGNED commands taken (--insecure-commands)")
        if args.command_secret is None:
            log.warning("--insecure-commands: any session on the bus may command the aircraft (within the envelope)")
    else:
        log.info("commands: off (no --accept-commands): no command is ever sent on the link")
    # with signing on, every frame decoded carries a verified signature (unsigned ones are dropped): a signed
    # heartbeat may move the autopilot's address, an unsigned one never reaches here
    pins = AddressPins(args.autopilot_address, args.autopilot_may_move or checker is not None) \
        if args.accept_commands else None
    ready()
    generation = source.generation
    created = 0
    said_missing: list[str] = []
    next_status = time.monotonic() + args.status_period_s
    try:
        while not stop.is_set():
            chunks = source.read(min(POLL_S, args.status_period_s))
            if chunks is None:
                log.info("end of %s", args.mavlink)
                break
            if source.generation != generation:
                generation = source.generation
                reader.framer.reset()
            if source.units:
                batches = [reader.unit(c) for c in chunks]
            elif chunks:
                batches = [reader.feed(c) for c in chunks]
            else:  # a quiet stream: a false start byte must not hold back the frames behind it
                batches = [reader.flush()]
            senders = getattr(source, "senders", None)
            for i, msgs in enumerate(batches):
                sender = senders[i] if senders and i < len(senders) else None
                for msg in msgs:
                    if pins is not None and not pinned(pins, msg, sender, counters):
                        continue
                    if gcs is not None:
                        gcs.heard(msg, sender)
                    streams.on_message(msg, time.monotonic())
                    if sender is not None and msg.get_type() == "HEARTBEAT" and is_autopilot(
                            msg.get_srcComponent(), int(msg.type), int(msg.autopilot)):
                        autopilot_at[msg.get_srcSystem()] = sender  # not a companion's (the sensor's) heartbeat
                    outs = decoder.on_message(msg)  # never raises: a bad message is a counted rejection
                    if commander is not None and pins is not None:
                        hand_over(commander, msg, outs, pins)
                    if outs:
                        try:
                            pub.outputs(outs)
                        except Exception as exc:
                            counters.reject("internal_error", f"publishing: {type(exc).__name__}: {exc}")
            request_streams(streams, packer, write, autopilot_at, counters)
            if commander is not None and decoder.created != created:
                created = decoder.created
                commander.watch(decoder.vehicle_ids)
            if time.monotonic() >= next_status:
                next_status = time.monotonic() + args.status_period_s
                missing = streams.missing(time.monotonic())
                if missing != said_missing:
                    log.info("autopilot streams missing: %s", ", ".join(missing) or "none")
                    said_missing = missing
                pub.status(decoder, commander, {f"stream_missing_{name}": 1 for name in missing})
    finally:
        if commander is not None:
            commander.stop()
        pub.outputs(decoder.finish())
        pub.status(decoder, commander)
        source.close()
        log.info("counters at exit: link %s, decoder %s", dict(sorted(counters.snapshot().items())),
                 dict(sorted(decoder.counters.snapshot().items())))
    return 0


def read_only(_data: bytes, _address: Any = None) -> None:
    raise OSError("a .tlog file is read, never written")


def request_streams(streams: StreamRequests, packer: Packer, write: LockedWriter, at: dict[int, Any],
                    counters: Counters) -> None:
    """Send the stream requests that are due (runtime/stream_requests.py); a link that cannot take them is counted,
    never fatal."""
    for (sysid, _compid), name, fields in streams.due(time.monotonic()):
        try:
            write(packer.encode(name, fields), at.get(sysid))
            counters.add("stream_requests")
        except Exception as exc:
            counters.add("stream_request_errors")
            log.debug("stream request: %s: %s", type(exc).__name__, exc)


def pinned(pins: AddressPins, msg: Any, sender: Any, counters: Counters) -> bool:
    """Whether `msg` from `sender` passes the autopilot's address pin (pinning.py); a dropped one is counted."""
    try:
        moves = pins.moves
        why = pins.admit(msg, sender)
    except Exception as exc:  # a message without the fields its type promises: not the autopilot's to steer with
        counters.reject("internal_error", f"address pin: {type(exc).__name__}: {exc}")
        return False
    if why is not None:
        counters.reject(why, f"{msg.get_type()} of {msg.get_srcSystem()}/{msg.get_srcComponent()} from {sender}, "
                             f"not the autopilot's pinned address")
        return False
    if pins.moves != moves:
        counters.add("autopilot_moves")
        log.warning("autopilot %d/%d moved: now heard at, and commanded on, %s (a signed link or "
                    "--autopilot-may-move)", msg.get_srcSystem(), msg.get_srcComponent(), sender)
    return True


def hand_over(commander: Commander, msg: Any, outs: list[Output], pins: AddressPins) -> None:
    """What the commander needs from one decoded message: the autopilot's state and address, or an answer. Only
    appends to its queue: the reader never waits on the link."""
    try:
        kind = msg.get_type()
        if kind in ("MISSION_ACK", "COMMAND_ACK"):
            commander.heard_answer(msg.get_srcSystem(), msg.get_srcComponent(), msg)
        elif kind == "HEARTBEAT":
            for _key, out in outs:
                if isinstance(out, AutopilotState):
                    sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
                    commander.heard_autopilot(out.vehicle, sysid, compid, pins.send_to(sysid, compid), out)
    except Exception as exc:  # never let the command path cost the reader a frame
        commander.bus.counters.reject("internal_error", f"commander hand-over: {type(exc).__name__}: {exc}")


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(SERVICE, build_parser(), run, argv, check=check)


if __name__ == "__main__":
    raise SystemExit(main())

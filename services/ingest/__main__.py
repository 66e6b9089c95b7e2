"""rssiloc ingest: MAVLink from the aircraft -> RSSI samples and positions on Zenoh.

Consumes: MAVLink (RSSI_SCAN, GLOBAL_POSITION_INT, SYSTEM_TIME) from `--mavlink CONN`: udpin:/udp:/udpout:HOST:PORT,
tcp:/tcpin:HOST:PORT, a serial DEVICE[,BAUD], or a .tlog file (`--rate asfast|realtime`).
Produces: RssiSample on rssiloc/{vehicle}/rssi/{channel} (an AdvancedPublisher with a cache of `--cache` samples
per key), VehiclePosition on rssiloc/{vehicle}/position (plain, at map rate), ServiceStatus (the counters) on
rssiloc/{vehicle}/status/ingest every `--status-period-s` of wall time and once at exit: each vehicle's status has
that vehicle's own counters, plus the counters of the link that belong to no vehicle (framing, CRC, signing, other
systems), prefixed `link_`.

Live inputs run until SIGINT/SIGTERM; a .tlog input is a one-shot conversion that exits 0 at the end of the file.
Nothing in the input can stop the service: every rejected byte, frame and value is counted by reason and logged.
"""

from __future__ import annotations

import argparse
import logging
import math
import re
import threading
import time
from collections import Counter
from collections.abc import Sequence

from rssiloc import __version__
from rssiloc.schemas import keys
from rssiloc.schemas.messages import ID_PATTERN, ServiceStatus
from rssiloc.services.ingest.decoder import DEFAULT_POSITION_RATE_HZ, Decoder, Output
from rssiloc.services.ingest.reader import MessageReader
from rssiloc.services.ingest.signing import SignatureChecker, load_key
from rssiloc.services.ingest.sources import check_conn, open_source
from rssiloc.services.runtime import mavlink_dialect
from rssiloc.services.runtime.bus import Bus
from rssiloc.services.runtime.counters import Counters
from rssiloc.services.runtime.service import Ready, add_common_args, default_instance, service_main

log = logging.getLogger("rssiloc.ingest")

SERVICE = "ingest"
DEFAULT_CACHE = keys.RSSI_CACHE  # the registry's rssi depth: a restarted estimator recovers the flight so far
POLL_S = 0.2  # longest wait for input before the loop looks at the stop flag and the status clock
NO_VEHICLE_YET = "unknown"  # status key before any vehicle has been heard (and no --vehicle given)
GCS_SYSID, GCS_COMPID = 255, 190  # the ids a ground station uses (MAV_COMP_ID_MISSIONPLANNER)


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
    if args.signing_key is not None:
        try:
            load_key(args.signing_key)
        except (OSError, ValueError) as exc:
            raise ValueError(f"--signing-key {args.signing_key}: {getattr(exc, 'strerror', None) or exc}") from None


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

    def status(self, decoder: Decoder) -> None:
        link: Counter[str] = Counter()
        for name, n in list(self.bus.counters.snapshot().items()) + list(decoder.shared.items()):
            link[name if name.startswith("link_") else f"link_{name}"] += n
        for vid in decoder.vehicle_ids or [self.fixed_vehicle or NO_VEHICLE_YET]:
            counters = {**link, **decoder.vehicle_counters(vid)}
            msg = ServiceStatus(decoder.newest_t_ns, vid, SERVICE, self.instance, counters, __version__)
            self.bus.publish(keys.status(vid, SERVICE), msg)


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    counters = bus.counters  # the link's: framing, CRC, signing; the decoder counts per vehicle
    try:
        checker = SignatureChecker(load_key(args.signing_key)) if args.signing_key else None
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
    log.info("reading %s%s", args.mavlink, " (signed frames required)" if checker else "")
    ready()
    generation = source.generation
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
            for msgs in batches:
                for msg in msgs:
                    outs = decoder.on_message(msg)  # never raises: a bad message is a counted rejection
                    if outs:
                        try:
                            pub.outputs(outs)
                        except Exception as exc:
                            counters.reject("internal_error", f"publishing: {type(exc).__name__}: {exc}")
            if time.monotonic() >= next_status:
                next_status = time.monotonic() + args.status_period_s
                pub.status(decoder)
    finally:
        pub.outputs(decoder.finish())
        pub.status(decoder)
        source.close()
        log.info("counters at exit: link %s, decoder %s", dict(sorted(counters.snapshot().items())),
                 dict(sorted(decoder.counters.snapshot().items())))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(SERVICE, build_parser(), run, argv, check=check)


if __name__ == "__main__":
    raise SystemExit(main())

"""rssiloc ingest: MAVLink from the aircraft -> RSSI samples and positions on Zenoh.

Entry: `main(argv)`; `run(bus, args, stop, ready)` is the service (until SIGINT/SIGTERM, or a .tlog's end).
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from collections.abc import Sequence

from rssiloc.services.ingest import options
from rssiloc.services.ingest.decoder import Decoder
from rssiloc.services.ingest.link import Link
from rssiloc.services.ingest.packer import gcs_heartbeat
from rssiloc.services.ingest.publisher import SERVICE
from rssiloc.services.ingest.reader import MessageReader
from rssiloc.services.ingest.signing import SignatureChecker
from rssiloc.services.ingest.sources import open_source
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.bus.service import Ready, add_common_args, service_main
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.mavlink.signing_key import load_key

log = logging.getLogger("rssiloc.ingest")

POLL_S = 0.2  # longest wait for input before the loop looks at the stop flag and the status clock


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rssiloc ingest", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    options.add_link_args(p)
    options.add_gcs_report_args(p)
    options.add_command_args(p)
    options.add_envelope_args(p)
    add_common_args(p)
    return p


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
        source = open_source(args.mavlink, args.rate, on_error, heartbeat=gcs_heartbeat)
    except (OSError, ValueError) as exc:
        log.error("cannot open %s: %s", args.mavlink, exc)
        return 2
    link = Link(bus, args, source, reader, decoder, secret)
    ready()
    next_status = time.monotonic() + args.status_period_s
    try:
        while not stop.is_set():
            if not link.read(min(POLL_S, args.status_period_s)):
                log.info("end of %s", args.mavlink)
                break
            if time.monotonic() >= next_status:
                next_status = time.monotonic() + args.status_period_s
                link.status()
    finally:
        link.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(SERVICE, build_parser(), run, argv, check=options.check)


if __name__ == "__main__":
    raise SystemExit(main())

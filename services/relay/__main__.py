"""`rssiloc relay`: one copy of every sample over the radio, kept onboard until the ground has it.

`--role onboard` (on the aircraft, beside ingest): subscribes the vehicle's samples (with history and recovery from
ingest's cache, so a relay restart loses nothing ingest still holds), calibrations and truth; writes each scan as
one compact batch (relay/codec.py, ~7 bytes a sample) into a persistent bounded store (`--store DIR`,
relay/store.py) and publishes it on `rssiloc/{vehicle}/radio/live` at high priority; answers
`rssiloc/{vehicle}/radio/history?from=A;to=B;max_bytes=N` from the store at background priority.

`--role gcs` (on the ground): receives the live batches, keeps its own store, and republishes every sample,
calibration and truth on its original key with the registry's delivery (the AdvancedPublisher cache there serves
every GCS consumer locally: estimator, recorder, view, a restarted anything), each exactly once. Gaps (an outage,
a GCS restart, a late start) are fetched from the onboard store in chunks of `--chunk-s` of `--history-share` of
`--link-bps` (relay/catchup.py): any outage catches up, live batches first. A restarted GCS relay republishes its
own store from disk and fetches only what it never had.

Deploy with the relay's router configs (deploy/relay/), whose access control keeps the raw sample keys off the
radio, so only the relay's copy crosses.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from rssiloc import __version__
from rssiloc.schemas import keys
from rssiloc.schemas.messages import ServiceStatus
from rssiloc.services.relay.ground import Ground
from rssiloc.services.relay.onboard import Onboard
from rssiloc.services.runtime.bus.arg_types import positive
from rssiloc.services.runtime.bus.service import Ready, add_common_args, service_main
from rssiloc.services.runtime.bus.zenoh_bus import Bus


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rssiloc relay", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--role", choices=("onboard", "gcs"), required=True, help="which end of the radio")
    parser.add_argument("--vehicle", required=True, help="vehicle id (as ingest names it: v{system id})")
    parser.add_argument("--store", type=Path, required=True, metavar="DIR", help="the persistent batch store")
    parser.add_argument("--store-max-mb", type=positive(1e6), default=256.0, help="bound of the store (default 256 MB)")
    parser.add_argument("--link-bps", type=positive(1e9), default=57600.0, help="the radio's rate, bit/s (gcs)")
    parser.add_argument("--history-share", type=positive(1.0), default=0.8,
                        help="share of --link-bps the catch-up may use on average (gcs; default 0.8)")
    parser.add_argument("--chunk-s", type=positive(60.0), default=1.0,
                        help="one history chunk is this many seconds of the catch-up's share of the link; the live "
                             "data it delays waits at most about that long (gcs; default 1)")
    parser.add_argument("--chunk-timeout-s", type=positive(600.0), default=8.0,
                        help="one history chunk's timeout (gcs)")
    parser.add_argument("--status-period-s", type=positive(3600.0), default=1.0, help="status period (s)")
    add_common_args(parser)
    return parser


def check(args: argparse.Namespace) -> None:
    keys.radio_live(args.vehicle)  # ValueError for a bad id
    if not 0 < args.history_share <= 1:
        raise ValueError(f"--history-share {args.history_share}: must be in (0, 1]")
    if args.store.exists() and not args.store.is_dir():
        raise ValueError(f"--store {args.store} is not a directory")


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    role: Onboard | Ground = Onboard(bus, args) if args.role == "onboard" else Ground(bus, args, stop)
    role.start()
    ready()
    instance = args.instance or f"relay-{args.role}"
    status_key = keys.status(args.vehicle, f"relay-{args.role}")
    last_status = 0.0
    try:
        while not stop.is_set():
            if isinstance(role, Onboard):
                role.tick()
            now = time.monotonic()
            if now - last_status >= args.status_period_s:
                counters = {**bus.counters.snapshot(), **role.status_counters()}
                bus.publish(status_key, ServiceStatus(0, args.vehicle, f"relay-{args.role}", instance, counters,
                                                      __version__))
                last_status = now
            stop.wait(0.02)
        if isinstance(role, Onboard):
            role.first_arrival = 0.0
            role.tick()
    finally:
        role.store.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("relay", build_parser(), run, argv, check)


if __name__ == "__main__":
    sys.exit(main())

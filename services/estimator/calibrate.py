"""`rssiloc calibrate`: publish one Calibration entered by hand (source "manual").

Produces  rssiloc/{vehicle}/calibration/{channel}  Calibration (AdvancedPublisher, cache 1)
An estimator already running receives it live; one that starts while this command lingers fetches it from the
cache. The command exits once a subscriber matched the key (plus a short grace for delivery) or after --linger s.
t_ns is the time the operator entered it (this machine's clock: for a hand calibration the operator is the source).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import threading
import time
from collections.abc import Sequence

import msgspec

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Calibration
from rssiloc.schemas.validation import encode
from rssiloc.services.runtime.bus.service import Ready, add_common_args, service_main
from rssiloc.services.runtime.bus.zenoh_bus import Bus

log = logging.getLogger("rssiloc.calibrate")
DELIVERY_GRACE_S = 0.5  # after a match: time for the put (and a late subscriber's history query) to complete


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rssiloc calibrate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--channel", type=int, required=True, help="receiver channel, 0..255")
    p.add_argument("--p0", type=float, required=True, metavar="DBM", help="received power at d0, dBm")
    p.add_argument("--d0", type=float, required=True, metavar="M", help="reference distance, m (the paper: 100)")
    p.add_argument("--n", type=float, required=True, metavar="N", help="path-loss exponent")
    p.add_argument("--sigma", type=float, default=0.0, metavar="DB", help="shadowing standard deviation, dB")
    p.add_argument("--vehicle", default="v1", help="vehicle id (default v1, the ingest's id of MAVLink system 1)")
    p.add_argument("--linger", type=float, default=3.0, metavar="S",
                   help="seconds to wait for a subscriber before exiting anyway (default 3)")
    p.add_argument("--json", action="store_true",
                   help="print what was published (key, calibration, whether a subscriber matched) as JSON")
    add_common_args(p)
    return p


def make_calibration(args: argparse.Namespace, t_ns: int) -> Calibration:
    return Calibration(t_ns, args.vehicle, args.channel, args.p0, args.d0, args.n, args.sigma, 0, "manual")


def check(args: argparse.Namespace) -> None:
    """Every flag before any session: ids as key chunks, numbers finite and inside the Calibration schema's bounds
    (a ValueError of one line; service_main exits 2)."""
    for flag, value in (("--p0", args.p0), ("--d0", args.d0), ("--n", args.n), ("--sigma", args.sigma),
                        ("--linger", args.linger)):
        if not math.isfinite(value):
            raise ValueError(f"{flag} must be a finite number, not {value}")
    if args.linger < 0:
        raise ValueError(f"--linger must be >= 0 s, not {args.linger}")
    keys.calibration(args.vehicle, args.channel)  # ValueError naming the bad vehicle id or channel
    try:
        encode(make_calibration(args, 0))
    except ValueError as exc:  # a MessageError: the field and its bound (p0_dbm, d0_m, n, sigma_db)
        raise ValueError(f"calibration out of range: {exc}") from None


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    try:
        key = keys.calibration(args.vehicle, args.channel)
        cal = make_calibration(args, time.time_ns())
        bus.publish(key, cal)
    except Exception as exc:  # check() passed, so only a clock outside the schema's window gets here
        log.error("%s", exc)
        return 2
    ready()
    matched = bus.wait_for_subscriber(key, args.linger, stop)
    if matched:
        stop.wait(DELIVERY_GRACE_S)
    log.info("published %s: P0=%.1f dBm at %.0f m, n=%.2f (%s)", key, cal.p0_dbm, cal.d0_m, cal.n,
             "a subscriber matched" if matched else "no subscriber matched")
    if args.json:
        print(json.dumps({"key": key, "calibration": msgspec.to_builtins(cal), "matched": matched}))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("calibrate", build_parser(), run, argv, check)



if __name__ == "__main__":
    raise SystemExit(main())

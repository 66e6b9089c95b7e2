"""`rssiloc estimator`: the live estimator service.

Consumes  rssiloc/{vehicle}/rssi/{channel}          RssiSample   (AdvancedSubscriber, history)
          rssiloc/{vehicle}/calibration/{channel}   Calibration  (AdvancedSubscriber, history: late calibrations too)
Produces  rssiloc/{vehicle}/estimate/{channel}/{site}  Estimate  (AdvancedPublisher, cache 1: latest for late joiners)
          rssiloc/{vehicle}/calibration/{channel}   Calibration  (source first-loiter, with --beacon; cache 1)
          rssiloc/{vehicle|all}/status/estimator    ServiceStatus (every STATUS_PERIOD_S)
The logic is engine.Estimator; Zenoh callbacks only enqueue, one thread computes (deterministic order).
"""

from __future__ import annotations

import argparse
import logging
import queue
import threading
import time
from collections.abc import Sequence

from schemas import keys
from schemas.messages import Calibration, RssiSample, ServiceStatus
from services.estimator.cli_args import (
    add_calibration_args,
    add_method_args,
    engine_config,
    parse_beacon,
    parse_channels,
    parse_methods,
)
from services.estimator.engine import DEFAULT_METHOD, METHODS, EngineConfig, Estimator, Outputs
from services.runtime.bus import Bus
from services.runtime.service import Ready, add_common_args, default_instance, service_main

log = logging.getLogger("rssiloc.estimator")
STATUS_PERIOD_S = 5.0  # a human watching a dashboard; cheap on a thin radio link
POLL_S = 0.2  # how often the loop checks the stop event when idle


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rssiloc estimator", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--site", required=True, help="where this estimator runs: onboard, gcs, ... (a key chunk)")
    p.add_argument("--method", action="append", type=parse_methods, default=None, metavar="|".join(METHODS),
                   help="estimation method(s): a name, a comma list or 'all' "
                        f"(repeatable; default {DEFAULT_METHOD}); every method "
                        "publishes on the same estimate key, told apart by the Estimate's `method` field")
    p.add_argument("--channels", type=parse_channels, default=None, metavar="0,1|all",
                   help="channels to estimate (default all, except the beacon's)")
    p.add_argument("--vehicle", default="*", help="vehicle id to follow, or * for all (default *)")
    p.add_argument("--beacon", type=parse_beacon, default=None, metavar="CHANNEL,LAT,LON[,HEIGHT_M]",
                   help="reference transmitter of known position: fit P0 (d0=100 m) and n on its samples during the "
                        "first loiter and publish the calibration for every target channel")
    add_calibration_args(p)
    add_method_args(p)
    add_common_args(p)
    return p


def make_config(parser: argparse.ArgumentParser, args: argparse.Namespace) -> EngineConfig:
    return engine_config(parser, args, args.site)


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    try:
        config = make_config(build_parser(), args)  # a bad --site or --fuse id is a ValueError here
    except ValueError as exc:
        log.error("%s", exc)
        return 2
    engine = Estimator(config)
    inbox: queue.Queue[RssiSample | Calibration] = queue.Queue()
    counters = bus.counters
    bus.subscribe(keys.rssi_all(args.vehicle), RssiSample, lambda _k, m: inbox.put(m), history=True)
    bus.subscribe(keys.calibration_all(args.vehicle), Calibration, lambda _k, m: inbox.put(m), history=True)
    instance = args.instance or default_instance()
    status_vehicle = "all" if args.vehicle == "*" else args.vehicle
    ready()
    log.info("site %s, methods %s, every %d samples, channels %s", config.site, ",".join(config.methods),
             config.every, "all" if config.channels is None else sorted(config.channels))
    next_status = time.monotonic() + STATUS_PERIOD_S
    while not stop.is_set():
        try:
            msg = inbox.get(timeout=POLL_S)
        except queue.Empty:
            msg = None
        if msg is not None:
            if isinstance(msg, RssiSample):
                counters.add("samples")
                out = engine.on_sample(msg)
            else:
                counters.add("calibrations_received")
                out = engine.on_calibration(msg)
            publish(bus, out)
        if time.monotonic() >= next_status:
            next_status += STATUS_PERIOD_S
            snap = counters.snapshot()
            snap["ignored_channel"] = engine.ignored
            bus.publish(keys.status(status_vehicle, "estimator"),
                        ServiceStatus(engine.newest_t_ns, status_vehicle, "estimator", instance, snap))
    return 0


def publish(bus: Bus, out: Outputs) -> None:
    for cal in out.calibrations:
        bus.publish(keys.calibration(cal.vehicle, cal.channel), cal, cache=1)
        bus.counters.add("calibrations_published")
    for est in out.estimates:
        bus.publish(keys.estimate(est.vehicle, est.channel, est.site), est, cache=1)
        bus.counters.add("estimates_published")
        log.debug("estimate %s ch %d %s it %d: %.6f %.6f", est.vehicle, est.channel, est.method, est.iteration,
                  est.lat, est.lon)


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("estimator", build_parser(), run, argv)


if __name__ == "__main__":
    raise SystemExit(main())

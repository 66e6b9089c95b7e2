"""`rssiloc estimator`: the live estimator service.

Consumes  rssiloc/{vehicle}/rssi/{channel}          RssiSample   (AdvancedSubscriber, history)
          rssiloc/{vehicle}/calibration/{channel}   Calibration  (AdvancedSubscriber, history: late calibrations too)
Produces  rssiloc/{vehicle}/estimate/{channel}/{site}  Estimate  (AdvancedPublisher, cache 1: latest for late joiners)
          rssiloc/{vehicle}/calibration/{channel}   Calibration  (source first-loiter, with --beacon; cache 1)
          rssiloc/{vehicle|all}/status/estimator    ServiceStatus (every STATUS_PERIOD_S)
The logic is engine.Estimator; Zenoh callbacks only enqueue, one thread computes (deterministic order).
No input stops the loop: an exception from the engine or from publishing its outputs is a counted, logged rejection
of that one input (rejected_engine_error, rejected_publish_error; the engine's own Rejected by its reason).
Status: with --vehicle V it hears only V's keys, so every counter is V's, published under V; following '*', it
publishes one status under `all`, the totals over every vehicle (a status per vehicle for any id a publisher makes
up would be the unbounded per-id state --max-tracks exists to prevent).
"""

from __future__ import annotations

import argparse
import logging
import queue
import threading
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import NoReturn

from rssiloc import __version__
from rssiloc.schemas import keys
from rssiloc.schemas.messages import Calibration, RssiSample, ServiceStatus
from rssiloc.services.estimator.cli_args import (
    add_calibration_args,
    add_method_args,
    engine_config,
    parse_beacon,
    parse_channels,
    parse_methods,
)
from rssiloc.services.estimator.engine import (
    DEFAULT_METHOD,
    MAX_TRACKS,
    METHODS,
    EngineConfig,
    Estimator,
    Outputs,
    Rejected,
)
from rssiloc.services.runtime.bus.service import Ready, add_common_args, default_instance, service_main
from rssiloc.services.runtime.bus.zenoh_bus import Bus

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
    p.add_argument("--max-tracks", type=int, default=MAX_TRACKS, metavar="N",
                   help=f"(vehicle, channel) tracks kept, least recently fed evicted (default {MAX_TRACKS})")
    add_calibration_args(p)
    add_method_args(p)
    add_common_args(p)
    return p


def make_config(parser: argparse.ArgumentParser, args: argparse.Namespace) -> EngineConfig:
    return replace(engine_config(parser, args, args.site), max_tracks=args.max_tracks)


class _OneLine(argparse.ArgumentParser):
    """A parser whose error() raises ValueError: the shared flag checks, as one line for service_main."""

    def error(self, message: str) -> NoReturn:
        raise ValueError(message)


def check(args: argparse.Namespace) -> None:
    """Every flag, before any session opens: ValueError with one line (service_main exits 2)."""
    try:
        keys.estimate("v", 0, args.site)
    except ValueError as exc:
        raise ValueError(f"--site: {exc}") from None
    if args.vehicle != "*":
        try:
            keys.rssi(args.vehicle, 0)
        except ValueError as exc:
            raise ValueError(f"--vehicle: {exc} (or * for every vehicle)") from None
    if args.fuse is not None:
        try:
            keys.estimate(args.fuse, 0, "v")
        except ValueError as exc:
            raise ValueError(f"--fuse: {exc}") from None
    if args.max_tracks < 1:
        raise ValueError(f"--max-tracks must be >= 1, not {args.max_tracks}")
    make_config(_OneLine(prog="rssiloc estimator"), args)  # flags that contradict each other (--p0 without --n...)


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    config = make_config(_OneLine(prog="rssiloc estimator"), args)  # check() passed: cannot raise
    engine = Estimator(config)
    inbox: queue.Queue[RssiSample | Calibration] = queue.Queue()
    counters = bus.counters
    bus.subscribe(keys.rssi_all(args.vehicle), RssiSample, lambda _k, m: inbox.put(m))  # registry: history, recovery
    bus.subscribe(keys.calibration_all(args.vehicle), Calibration, lambda _k, m: inbox.put(m))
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
            handle(bus, engine, msg)
        if time.monotonic() >= next_status:
            next_status += STATUS_PERIOD_S
            snap = counters.snapshot()
            snap["ignored_channel"] = engine.ignored
            snap["evicted_tracks"] = engine.evicted
            snap["restarted_tracks"] = engine.restarted
            try:
                bus.publish(keys.status(status_vehicle, "estimator"),
                            ServiceStatus(engine.newest_t_ns, status_vehicle, "estimator", instance, snap, __version__))
            except Exception:  # a status is news, not a reason to stop estimating
                counters.add("status_errors")
                log.exception("status not published")
    return 0


def handle(bus: Bus, engine: Estimator, msg: RssiSample | Calibration) -> None:
    """One input through the engine and out onto the bus; any exception is that input's counted rejection."""
    counters = bus.counters
    what = f"{type(msg).__name__} {msg.vehicle} channel {msg.channel} t_ns {msg.t_ns}"
    try:
        if isinstance(msg, RssiSample):
            counters.add("samples")
            out = engine.on_sample(msg)
        else:
            counters.add("calibrations_received")
            out = engine.on_calibration(msg)
    except Rejected as exc:
        counters.reject(exc.reason, str(exc))
        return
    except Exception as exc:  # a bug or an input no check foresaw: this one input is lost, the service is not
        counters.reject("engine_error", f"{what}: {type(exc).__name__}: {exc}")
        log.debug("engine error on %s", what, exc_info=True)
        return
    try:
        publish(bus, out)
    except Exception as exc:
        counters.reject("publish_error", f"{what}: {type(exc).__name__}: {exc}")
        log.debug("publish error on %s", what, exc_info=True)


def publish(bus: Bus, out: Outputs) -> None:
    for cal in out.calibrations:
        bus.publish(keys.calibration(cal.vehicle, cal.channel), cal)
        bus.counters.add("calibrations_published")
    for est in out.estimates:
        bus.publish(keys.estimate(est.vehicle, est.channel, est.site), est)
        bus.counters.add("estimates_published")
        log.debug("estimate %s ch %d %s it %d: %.6f %.6f", est.vehicle, est.channel, est.method, est.iteration,
                  est.lat, est.lon)


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("estimator", build_parser(), run, argv, check)


if __name__ == "__main__":
    raise SystemExit(main())

"""`rssiloc planner`: the closed-loop search planner of one vehicle.

Consumes  rssiloc/{vehicle}/position                 VehiclePosition (the planning clock: a step per second of it)
          rssiloc/{vehicle}/rssi/{channel}           RssiSample      (history: the flight so far)
          rssiloc/{vehicle}/calibration/{channel}    Calibration     (history)
          rssiloc/{vehicle}/estimate/{channel}/{site} Estimate       (history; method ml only, --estimate-site)
          rssiloc/{vehicle}/autopilot                AutopilotState  (commands only while it says GUIDED)
          rssiloc/{vehicle}/guidance/ack             GuidanceAck     (counted; a refused command is sent again)
          rssiloc/{vehicle}/guidance/plan            GuidancePlan    (history: a restarted planner resumes from it)
Produces  rssiloc/{vehicle}/guidance/plan            GuidancePlan    (every planning step, 1 Hz of source time)
          rssiloc/{vehicle}/guidance/command         GuidanceCommand (only with --engage, only in GUIDED; its source
                                                                      this instance, signed with --command-key)
          rssiloc/{vehicle}/status/planner           ServiceStatus   (every STATUS_PERIOD_S)

Zenoh callbacks only store the newest inputs; the one that moves the source time past the next step (one per second)
also takes the step's snapshot (O(channels): the samples are views) and wakes the planning thread, which plans on
that snapshot (one it could not keep up with is replaced by the newer, counted `steps_skipped`), runs the state
machine (machine.py; its strategy strategy.py), and publishes. So planning never blocks a callback, and each step
plans on what had arrived when the source clock crossed it, however long the planning thread takes. (Zenoh runs each
subscriber's callbacks on its own thread, so inputs on different keys that arrive within a few ms may land on either
side of a step; the machine itself is a pure function of its inputs: the same inputs give the same decisions.)
When no input at all arrives for STALE_WALL_S of this computer's time (a lost link freezes the source clock), a
`stale` plan says so every second; that clock never decides anything else.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from collections.abc import Sequence

from rssiloc.schemas import keys
from rssiloc.schemas.messages import (
    AutopilotState,
    Calibration,
    Estimate,
    GuidanceAck,
    GuidancePlan,
    RssiSample,
    VehiclePosition,
)
from rssiloc.services.planner import options, strategies
from rssiloc.services.planner.machine import Planner
from rssiloc.services.planner.options import check, make_config
from rssiloc.services.planner.planning import publish_stale, publish_status, step
from rssiloc.services.planner.seal import Seal, command_source
from rssiloc.services.planner.store import HISTORY_SETTLE_S, Store
from rssiloc.services.runtime.bus.service import Ready, default_instance, service_main
from rssiloc.services.runtime.bus.zenoh_bus import Bus

log = logging.getLogger("rssiloc.planner")
STATUS_PERIOD_S = 5.0  # as the estimator: a human watching a dashboard
STALE_WALL_S = 3.0  # no input for this long on this computer's clock: say `stale` (nothing is commanded anyway)
POLL_S = 0.2


def build_parser() -> argparse.ArgumentParser:
    """The flags (options.py), with this module's docstring as --help's description."""
    return options.parser(__doc__)


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    config = make_config(args, args.fence_obj)
    machine = Planner(config, strategies.make(args.strategy))  # the method imports here: --help needs no warm-up
    store = Store()
    v = args.vehicle
    bus.subscribe(keys.position(v), VehiclePosition, store.on_position)
    bus.subscribe(keys.autopilot(v), AutopilotState, store.on_autopilot)
    bus.subscribe(keys.rssi_all(v), RssiSample, store.on_sample)
    bus.subscribe(keys.calibration_all(v), Calibration, store.on_calibration)
    bus.subscribe(keys.estimate_all(v, args.estimate_site), Estimate, store.on_estimate)
    bus.subscribe(keys.guidance_ack(v), GuidanceAck, store.on_ack)
    bus.subscribe(keys.guidance_plan(v), GuidancePlan, store.on_plan)
    instance = args.instance or default_instance()
    seal = Seal(command_source(instance), args.command_secret)
    ready()
    log.info("vehicle %s, %s, %s, alt %g m (band %g-%g), fence of %d corners and %d no-go zones, found at r95 <= %g m",
             v, config.airframe.name, "ENGAGED" if config.engage else "advisory", config.alt_m, config.alt_min_m,
             config.alt_max_m, len(config.fence.rings_xy[0]) - 1, len(config.fence.rings_xy) - 1,
             config.found_radius_m)
    # the publishers' caches (estimates, calibrations, samples, a previous plan) answer the subscribers' history
    # queries one key at a time: a first step on half of them could plan a found channel, or hand back early
    stop.wait(HISTORY_SETTLE_S)
    store.settle()
    last_state = None
    next_status = time.monotonic() + STATUS_PERIOD_S
    next_stale_wall = 0.0
    while not stop.is_set():
        woke = store.wake.wait(POLL_S)
        if woke:
            store.wake.clear()
            last_state = step(bus, machine, store, last_state, seal)
        else:
            wall = time.monotonic()
            idle = wall - store.last_input_wall
            if store.latest.now_ns and idle > STALE_WALL_S and wall >= next_stale_wall:
                next_stale_wall = wall + 1.0
                publish_stale(bus, machine, store, f"no input for {idle:.0f} s")
                last_state = "stale"
        if time.monotonic() >= next_status:
            next_status += STATUS_PERIOD_S
            publish_status(bus, machine, store, instance)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("planner", build_parser(), run, argv, check)


if __name__ == "__main__":
    raise SystemExit(main())

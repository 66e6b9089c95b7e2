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
import secrets
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

import msgspec
import numpy as np

from rssiloc import __version__
from rssiloc.schemas import keys
from rssiloc.schemas.messages import (
    AutopilotState,
    Calibration,
    Estimate,
    GuidanceAck,
    GuidanceCommand,
    GuidancePlan,
    RssiSample,
    ServiceStatus,
    VehiclePosition,
)
from rssiloc.services.planner import safety, strategies
from rssiloc.services.planner.machine import AFTER_FOUND, DEFAULT_TIME_BUDGET_S, Inputs, Planner, PlannerConfig
from rssiloc.services.planner.search_state import ChannelView, SampleTrack
from rssiloc.services.planner.strategies import DEFAULT_STRATEGY, STRATEGY_TABLE
from rssiloc.services.runtime import command_auth
from rssiloc.services.runtime.airframes import AIRFRAMES
from rssiloc.services.runtime.arg_types import finite, positive
from rssiloc.services.runtime.bus import Bus
from rssiloc.services.runtime.fence import Fence, FenceError, load_fence
from rssiloc.services.runtime.service import Ready, add_common_args, default_instance, service_main
from rssiloc.services.runtime.source_clock import SourceClock

log = logging.getLogger("rssiloc.planner")
NS = 1_000_000_000
STEP_NS = NS  # one planning step per second of source time
STATUS_PERIOD_S = 5.0  # as the estimator: a human watching a dashboard
STALE_WALL_S = 3.0  # no input for this long on this computer's clock: say `stale` (nothing is commanded anyway)
POLL_S = 0.2
HISTORY_SETTLE_S = 3.0  # after start, before the first step: the late-joiner history arrives (ms on a LAN)
MAX_SAMPLES = 36_000  # per channel: ten hours of 1 Hz scans; older ones are dropped first
MAX_CHANNELS = 256  # every channel id there is
ML = "ml"  # the one method with a covariance and a 95% radius
MAX_ID = 64  # schemas.messages.ID_PATTERN: a key chunk of 1-64 characters


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rssiloc planner", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--vehicle", required=True, help="vehicle id as ingest names it (v{system id})")
    p.add_argument("--fence", required=True, metavar="FILE",
                   help="geofence: a GeoJSON Polygon, Feature or FeatureCollection (RFC 7946 lon/lat; holes and "
                        "features with properties {\"rssiloc\": \"no-go\"} are no-go zones)")
    p.add_argument("--airframe", required=True, choices=sorted(AIRFRAMES), help="the aircraft's limits")
    p.add_argument("--alt-m", type=positive(5000.0), default=40.0, metavar="M",
                   help="altitude to search at, m above home (default 40)")
    p.add_argument("--alt-min-m", type=finite(-1000.0, 5000.0), default=None, metavar="M",
                   help="lowest waypoint altitude allowed, m above home (default --alt-m)")
    p.add_argument("--alt-max-m", type=finite(-1000.0, 5000.0), default=None, metavar="M",
                   help="highest waypoint altitude allowed, m above home (default --alt-m)")
    p.add_argument("--found-radius-m", type=positive(100_000.0), default=20.0, metavar="M",
                   help="a channel is found when its 95%% radius is at most this (default 20)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--advisory", dest="engage", action="store_false",
                      help="publish plans, command nothing (the default)")
    mode.add_argument("--engage", dest="engage", action="store_true",
                      help="also publish guidance commands, only while the autopilot is in GUIDED")
    p.set_defaults(engage=False)
    p.add_argument("--estimate-site", default="onboard", metavar="SITE",
                   help="whose ml estimates to plan on (default onboard: the estimator that survives link loss)")
    p.add_argument("--min-command-interval-s", type=finite(0.5, 3600.0), default=2.0, metavar="S",
                   help="at most one command per S seconds of source time (default 2)")
    p.add_argument("--strategy", choices=sorted(STRATEGY_TABLE), default=DEFAULT_STRATEGY,
                   help="how to search: " + "; ".join(f"{k}: {v[1]}" for k, v in STRATEGY_TABLE.items())
                        + f" (default {DEFAULT_STRATEGY})")
    p.add_argument("--after-found", choices=AFTER_FOUND, default="hand-back",
                   help="once every channel heard is found: hand-back (hold over the last estimate, the default) "
                        "or refine (go on shrinking the found regions until the time budget, then hand back)")
    p.add_argument("--time-budget-s", type=positive(86_400.0), default=DEFAULT_TIME_BUDGET_S, metavar="S",
                   help="search time from the first sample, s of source time; then the hand-back "
                        f"(default {DEFAULT_TIME_BUDGET_S:g})")
    p.add_argument("--command-key", default=None, metavar="FILE",
                   help="sign every command with this key (ingest's --command-key: 32 raw bytes, 64 hex digits, or a "
                        "passphrase; HMAC-SHA256), so ingest takes commands from this planner only")
    add_common_args(p)
    return p


def check(args: argparse.Namespace) -> None:
    """Every flag and the fence file, before any session: ValueError with one line (service_main exits 2)."""
    for flag, fn in (("--vehicle", lambda: keys.guidance_plan(args.vehicle)),
                     ("--estimate-site", lambda: keys.estimate("v", 0, args.estimate_site))):
        try:
            fn()
        except ValueError as exc:
            raise ValueError(f"{flag}: {exc}") from None
    lo = args.alt_m if args.alt_min_m is None else args.alt_min_m
    hi = args.alt_m if args.alt_max_m is None else args.alt_max_m
    if not lo <= args.alt_m <= hi:
        raise ValueError(f"--alt-m {args.alt_m:g} is outside the band --alt-min-m {lo:g} .. --alt-max-m {hi:g}")
    try:
        args.fence_obj = load_fence(args.fence)
    except FenceError as exc:
        raise ValueError(str(exc)) from None
    args.command_secret = command_auth.load_command_key(args.command_key)


def make_config(args: argparse.Namespace, fence: Fence) -> PlannerConfig:
    return PlannerConfig(
        vehicle=args.vehicle, fence=fence, airframe=AIRFRAMES[args.airframe], alt_m=args.alt_m,
        alt_min_m=args.alt_m if args.alt_min_m is None else args.alt_min_m,
        alt_max_m=args.alt_m if args.alt_max_m is None else args.alt_max_m,
        found_radius_m=args.found_radius_m, engage=args.engage,
        min_command_interval_s=args.min_command_interval_s, time_budget_s=args.time_budget_s,
        after_found=args.after_found)


class _Samples:
    """One channel's samples, append-only numpy buffers (a snapshot is views of the first n rows: later appends
    write past n, so a snapshot never changes)."""

    def __init__(self) -> None:
        self.n = 0
        self.t = np.zeros(64, dtype=np.int64)
        self.f = np.zeros((5, 64))  # lat, lon, alt_m, rel_alt_m, rssi_dbm

    def add(self, s: RssiSample) -> None:
        if self.n == MAX_SAMPLES:  # drop the oldest half at once: amortised O(1), snapshots keep their copies
            keep = MAX_SAMPLES // 2
            self.t = self.t[self.n - keep:self.n].copy()
            self.f = self.f[:, self.n - keep:self.n].copy()
            self.n = keep
        if self.n == self.t.shape[0]:
            self.t = np.concatenate([self.t, np.zeros_like(self.t)])
            self.f = np.concatenate([self.f, np.zeros_like(self.f)], axis=1)
        self.t[self.n] = s.t_ns
        self.f[:, self.n] = (s.lat, s.lon, s.alt_m, s.rel_alt_m, s.rssi_dbm)
        self.n += 1

    def view(self) -> SampleTrack:
        n, f = self.n, self.f
        track = SampleTrack(self.t[:n], f[0, :n], f[1, :n], f[2, :n], f[3, :n], f[4, :n])
        for a in (track.t_ns, track.lat, track.lon, track.alt_m, track.rel_alt_m, track.rssi_dbm):
            a.flags.writeable = False
        return track


@dataclass
class _Latest:
    position: VehiclePosition | None = None
    autopilot: AutopilotState | None = None
    now_ns: int = 0
    first_sample_ns: int | None = None


class Store:
    """The newest inputs, written by Zenoh callbacks, read by the planning thread (one lock, held briefly)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.latest = _Latest()
        self.estimates: dict[int, Estimate] = {}
        self.calibrations: dict[int, Calibration] = {}
        self.samples: dict[int, _Samples] = {}
        self.acks: list[GuidanceAck] = []
        self.resume: GuidancePlan | None = None
        self.published_plan = False
        self.wake = threading.Event()
        self.next_step_ns: int | None = None
        self.last_input_wall = time.monotonic()
        self.ignored_methods = 0
        self.skipped = 0
        self.pending: Inputs | None = None
        self.settled = False  # no step before the history has had HISTORY_SETTLE_S to arrive
        self.clock = SourceClock()  # a lone wild timestamp (a year ahead) neither moves "now" nor becomes an input

    def settle(self) -> None:
        """The history has had its time: the first step plans on everything now, then one per second."""
        with self.lock:
            self.settled = True
            if self.latest.now_ns:
                self.next_step_ns = (self.latest.now_ns // STEP_NS + 1) * STEP_NS
                self.pending = self._inputs()
                self.wake.set()

    def _clock(self, t_ns: int) -> None:
        """Advance the source clock (under the lock; the time already admitted); wake the planner once it passes
        the next step."""
        self.last_input_wall = time.monotonic()
        self.latest.now_ns = self.clock.now_ns
        if self.settled and (self.next_step_ns is None or self.latest.now_ns >= self.next_step_ns):
            self.next_step_ns = (self.latest.now_ns // STEP_NS + 1) * STEP_NS
            if self.pending is not None:
                self.skipped += 1  # the planner is still on an older step: this one replaces the one it missed
            # the step's inputs are what had arrived when the source clock crossed the step, whenever the planning
            # thread gets to it: a replay, or a busier computer, plans on the same data
            self.pending = self._inputs()
            self.wake.set()

    def on_position(self, _key: str, m: VehiclePosition) -> None:
        with self.lock:
            if not self.clock.admit(m.t_ns):
                return
            if self.latest.position is None or m.t_ns >= self.latest.position.t_ns:
                self.latest.position = m
            self._clock(m.t_ns)

    def on_autopilot(self, _key: str, m: AutopilotState) -> None:
        with self.lock:
            if not self.clock.admit(m.t_ns):
                return
            if self.latest.autopilot is None or m.t_ns >= self.latest.autopilot.t_ns:
                self.latest.autopilot = m
            self._clock(m.t_ns)

    def on_sample(self, _key: str, m: RssiSample) -> None:
        with self.lock:
            if not self.clock.admit(m.t_ns):
                return
            buf = self.samples.get(m.channel)
            if buf is None:
                if len(self.samples) >= MAX_CHANNELS:
                    return
                buf = self.samples[m.channel] = _Samples()
            buf.add(m)
            if self.latest.first_sample_ns is None or m.t_ns < self.latest.first_sample_ns:
                self.latest.first_sample_ns = m.t_ns
            self._clock(m.t_ns)

    def on_estimate(self, _key: str, m: Estimate) -> None:
        with self.lock:
            if m.method != ML:
                self.ignored_methods += 1
                return
            if m.t_ns > self.clock.now_ns + round(self.clock.jump_s * NS):  # an estimate never moves the clock
                self.clock.refused += 1
                return
            old = self.estimates.get(m.channel)
            if old is None or m.t_ns >= old.t_ns:
                self.estimates[m.channel] = m
            self.last_input_wall = time.monotonic()

    def on_calibration(self, _key: str, m: Calibration) -> None:
        with self.lock:
            old = self.calibrations.get(m.channel)
            if old is None or m.t_ns >= old.t_ns:
                self.calibrations[m.channel] = m

    def on_ack(self, _key: str, m: GuidanceAck) -> None:
        with self.lock:
            self.acks.append(m)

    def on_plan(self, _key: str, m: GuidancePlan) -> None:
        with self.lock:
            # a plan heard before this planner published its first is a previous planner's: resume from it (later
            # ones are this planner's own, delivered back to its session)
            if not self.published_plan and (self.resume is None or m.t_ns >= self.resume.t_ns):
                self.resume = m

    def _inputs(self) -> Inputs:
        """Everything now (under the lock): O(channels), the samples as views."""
        chans = sorted(set(self.samples) | set(self.estimates))
        views = {ch: ChannelView(ch, self.estimates.get(ch), self.calibrations.get(ch),
                                 self.samples[ch].view() if ch in self.samples else SampleTrack.empty())
                 for ch in chans}
        return Inputs(self.latest.now_ns, self.latest.position, self.latest.autopilot, views,
                      self.latest.first_sample_ns)

    def take(self) -> tuple[Inputs | None, list[GuidanceAck], GuidancePlan | None]:
        """The pending step's inputs (None when there is none), the acks since the last take, a plan to resume."""
        with self.lock:
            inputs, self.pending = self.pending, None
            acks, self.acks = self.acks, []
            resume, self.resume = self.resume, None
            return inputs, acks, resume

    def guided_now(self) -> bool:
        """The newest autopilot state, at the newest source time, still says GUIDED."""
        with self.lock:
            return safety.guided_reason(self.latest.now_ns, self.latest.autopilot) is None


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


def command_source(instance: str) -> str:
    """This process's `source` on its commands: the instance and a random suffix, so a planner restarted under the
    same --instance (and without the bus's plan history to resume its sequence from) starts a sequence of its own
    instead of being refused as a replay of its predecessor's."""
    return f"{instance[:MAX_ID - 7]}-{secrets.token_hex(3)}"


@dataclass(frozen=True)
class Seal:
    """What the service adds to each command the machine makes: its source (this planner's instance: ingest keeps a
    sequence per source, so a restarted planner is a new one) and, with --command-key, its HMAC-SHA256 tag."""

    source: str
    key: bytes | None = None

    def __call__(self, cmd: GuidanceCommand) -> GuidanceCommand:
        cmd = msgspec.structs.replace(cmd, source=self.source)
        return command_auth.sign(cmd, self.key) if self.key is not None else cmd


def step(bus: Bus, machine: Planner, store: Store, last_state: str | None, seal: Seal | None = None) -> str | None:
    """One planning step on the newest snapshot; any exception is that step's counted loss, never the service's."""
    counters = bus.counters
    try:
        inputs, acks, resume = store.take()
        if inputs is None:
            return last_state
        if resume is not None and not store.published_plan:
            machine.resume(resume)
            log.info("resumed from the previous plan: state %s, found %s, %d commands", resume.state,
                     list(resume.found), resume.commands_sent)
        for ack in acks:
            machine.on_ack(ack)
        out = machine.step(inputs, store.guided_now)
    except Exception as exc:
        counters.reject("planning_error", f"{type(exc).__name__}: {exc}")
        log.debug("planning error", exc_info=True)
        return last_state
    try:
        bus.publish(keys.guidance_plan(machine.config.vehicle), out.plan)
        store.published_plan = True
        counters.add("plans_published")
        if out.command is not None:
            bus.publish(keys.guidance_command(machine.config.vehicle), seal(out.command) if seal else out.command)
            counters.add("commands_published")
            log.info("command %d: %.7f %.7f %.0f m, loiter %.0f m (channel %s)", out.command.seq, out.command.lat,
                     out.command.lon, out.command.rel_alt_m, out.command.loiter_radius_m, out.command.channel)
    except Exception as exc:
        counters.reject("publish_error", f"{type(exc).__name__}: {exc}")
        log.debug("publish error", exc_info=True)
    state = out.plan.state
    if state == "refused":  # counted and logged (the first few, then every 1000th) besides the plan's own count
        counters.reject("unsafe_path", out.plan.reason or "")
    if state != last_state:
        log_fn = log.warning if state in ("stale", "refused") else log.info
        log_fn("plan %s%s", state, f": {out.plan.reason}" if out.plan.reason else "")
    return state


def publish_stale(bus: Bus, machine: Planner, store: Store, reason: str) -> None:
    try:
        with store.lock:
            now = store.latest.now_ns
        plan = machine.stale_plan(now, reason)
        bus.publish(keys.guidance_plan(machine.config.vehicle), plan)
        store.published_plan = True
        bus.counters.add("plans_published")
    except Exception as exc:
        bus.counters.reject("publish_error", f"{type(exc).__name__}: {exc}")


def publish_status(bus: Bus, machine: Planner, store: Store, instance: str) -> None:
    v = machine.config.vehicle
    snap = bus.counters.snapshot()
    snap.update(machine.counts)
    snap["commands_sent"] = machine.commands_sent
    snap["waypoints_refused"] = machine.refused
    snap["ignored_estimate_methods"] = store.ignored_methods
    snap["steps_skipped"] = store.skipped
    snap["wild_timestamps"] = store.clock.refused  # refused by the source clock (runtime/source_clock.py)
    with store.lock:
        now = store.latest.now_ns
    try:
        bus.publish(keys.status(v, "planner"), ServiceStatus(now, v, "planner", instance, snap, __version__))
    except Exception:  # a status is news, not a reason to stop planning
        bus.counters.add("status_errors")
        log.exception("status not published")


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("planner", build_parser(), run, argv, check)


if __name__ == "__main__":
    raise SystemExit(main())

"""The planner's state machine: one planning step turns the inputs at a source time into a GuidancePlan and, when
engaged and every gate (safety.py) passes, one GuidanceCommand. Pure: no Zenoh, no MAVLink, no wall clock.

Entry: `Planner.step(inputs)` -> `Step`; states: advisory, engaged, holding, found, stale, refused, done.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import msgspec

from rssiloc.schemas.messages import (
    AutopilotState,
    GuidanceAck,
    GuidanceCommand,
    GuidancePlan,
    VehiclePosition,
    Waypoint,
)
from rssiloc.services.planner import safety
from rssiloc.services.planner.found import is_found
from rssiloc.services.planner.search_state import ChannelView, Decision, SearchState
from rssiloc.services.planner.wind import WindEstimate
from rssiloc.services.runtime.airframes import AirframeLimits
from rssiloc.services.runtime.geo.fence import Fence
from rssiloc.services.runtime.geo.frame import geodesic_distance_m

NS = safety.NS
DEFAULT_TIME_BUDGET_S = 600.0  # the AERPAW challenge's 10-minute flight
AFTER_FOUND = ("hand-back", "refine")  # what every channel found leads to (--after-found)
RETARGET_M = 10.0  # a new target closer than this to the commanded one is not worth a command over the radio
RETARGET_ALT_M = 2.0
MAX_WAYPOINTS = 64  # GuidancePlan.waypoints' bound
# found takes this many qualifying estimates in a row: bench_search afar-twin, 6 of 50 flights were "found" on one
# estimate 23-164 m off (r95 13-18 m) that the next estimate did not confirm
CONFIRM_ESTIMATES = 2
# a hold over the estimate that only the aircraft's momentum refuses (a fast multirotor's swing) waits this long (s of
# source time) for the turn to pass the gate before the hand-back holds where the aircraft is instead
HANDBACK_WAIT_S = 15.0

Choose = Callable[[SearchState, int], Decision]


@dataclass(frozen=True)
class PlannerConfig:
    """The flags, checked: vehicle id, fence, airframe limits, altitude (m above home) and its band, found radius
    (m), engaged or advisory, command interval (s) and time budget (s), all in source time."""

    vehicle: str
    fence: Fence
    airframe: AirframeLimits
    alt_m: float
    alt_min_m: float
    alt_max_m: float
    found_radius_m: float = 20.0
    engage: bool = False
    min_command_interval_s: float = 2.0
    time_budget_s: float = DEFAULT_TIME_BUDGET_S
    after_found: str = "hand-back"

    def __post_init__(self) -> None:
        if self.after_found not in AFTER_FOUND:
            raise ValueError(f"after_found must be one of {', '.join(AFTER_FOUND)}, not {self.after_found!r}")


@dataclass(frozen=True)
class Inputs:
    """What the service holds at a planning step: the source time now (the newest data's), the newest position and
    autopilot state, every channel, and the first sample's source time (the time budget starts there)."""

    now_ns: int
    position: VehiclePosition | None
    autopilot: AutopilotState | None
    channels: Mapping[int, ChannelView]
    first_sample_ns: int | None = None


@dataclass(frozen=True)
class Step:
    plan: GuidancePlan
    command: GuidanceCommand | None


@dataclass
class _Target:
    lat: float
    lon: float
    rel_alt_m: float
    loiter_radius_m: float


@dataclass
class Planner:
    """The state machine (module docstring). `step` once per planning step; `on_ack` for each GuidanceAck; `resume`
    with the previous planner's last plan (from the bus)."""

    config: PlannerConfig
    choose: Choose
    found: set[int] = field(default_factory=set)
    seq: int = 0
    commands_sent: int = 0
    refused: int = 0
    done: bool = False
    counts: dict[str, int] = field(default_factory=dict)
    _last_command_ns: int | None = None
    _last_target: _Target | None = None
    _last_ack_ok: bool = True
    _was_guided: bool = False
    _handback: Waypoint | None = None
    _handback_sent: bool = False
    _handback_ready: bool = False  # the hand-back point passes the gate now (else it waits, HANDBACK_WAIT_S)
    _done_ns: int = 0
    # per channel toward found: (qualifying estimates in a row so far, t_ns, lat, lon of the newest estimate)
    _streak: dict[int, tuple[int, int, float, float]] = field(default_factory=dict)
    _search_channel: int | None = None
    _done_reason: str = ""
    _withheld: bool = False
    wind: WindEstimate = field(default_factory=WindEstimate)  # a fixed-wing's: its tracks are checked in it
    _wind_en: tuple[float, float] = (0.0, 0.0)  # this step's estimate

    def count(self, name: str, n: int = 1) -> None:
        self.counts[name] = self.counts.get(name, 0) + n

    # -- bus history -----------------------------------------------------------------------------------------------
    def resume(self, plan: GuidancePlan) -> None:
        """Carry on from a previous planner's last plan: its found channels, counters and sequence; a plan that was
        `done` stays done (the hand-back was given: nothing more is commanded)."""
        self.found |= set(plan.found)
        self.commands_sent = max(self.commands_sent, plan.commands_sent)
        self.refused = max(self.refused, plan.refused)
        self.seq = max(self.seq, plan.commands_sent)
        if plan.state == "done":
            self.done = True
            self._handback_sent = True
            if plan.waypoints:
                self._handback = plan.waypoints[0]
        self.count("resumed")

    def on_ack(self, ack: GuidanceAck) -> None:
        self.count(f"acks_{ack.result}".replace("-", "_"))
        self.seq = max(self.seq, ack.seq)
        if ack.seq == self.seq:
            self._last_ack_ok = ack.result == "accepted"

    # -- one planning step -----------------------------------------------------------------------------------------
    def step(self, inputs: Inputs, guided_now: Callable[[], bool] | None = None) -> Step:
        """The plan at inputs.now_ns and the command to publish, if any. `guided_now` is asked just before a command
        is returned (the service's newest autopilot state, which may be newer than `inputs`)."""
        cfg = self.config
        now = inputs.now_ns
        self.count("steps")
        estimates = [v.estimate.t_ns for v in inputs.channels.values() if v.estimate is not None]
        stale = safety.stale_reason(now, inputs.position, max(estimates) if estimates else None,
                                    inputs.first_sample_ns)
        guided = safety.guided_reason(now, inputs.autopilot)
        if guided is not None:
            self._was_guided = False
        current = self._current(inputs.channels)

        if stale is not None or inputs.position is None:
            self.count("stale_steps")
            return self._plan(now, "stale", (), current, reason=stale)
        position = inputs.position
        if cfg.airframe.min_turn_radius_m > 0.0:  # a multirotor's checks use its ground velocity: no wind needed
            self.wind.add(position)
            self._wind_en = self.wind.wind_en(cfg.airframe.cruise_mps)
        newly = self._update_found(inputs.channels)  # on fresh data: a found is announced, never lost in a stale step
        elapsed_s = (now - (inputs.first_sample_ns if inputs.first_sample_ns is not None else now)) / NS
        time_left_s = cfg.time_budget_s - elapsed_s
        searched = {ch for ch, v in inputs.channels.items() if v.estimate is not None}
        if newly and not self.done:
            self.count("found")
            return self._plan(now, "found", (), current,
                              reason=f"channel {', '.join(map(str, newly))} found: 95% radius <= "
                                     f"{cfg.found_radius_m:g} m")
        all_found = bool(searched) and searched <= self.found
        if not self.done and (time_left_s <= 0 or (all_found and cfg.after_found == "hand-back")):
            self.done = True
            self._done_ns = now
            self._handback = self._handback_point(inputs, position, now)
            why = "time budget spent" if time_left_s <= 0 else "every channel found"
            self.count("done")
            self._done_reason = why
        if self.done:
            return self._done_step(now, position, inputs, guided, guided_now)
        if not cfg.fence.contains_point(position.lat, position.lon):
            # nothing may be flown from outside: every path would cross the boundary (the pilot brings it back in)
            self.count("refused_plans")
            return self._plan(now, "refused", (), current, reason="the aircraft is outside the fence")
        state = SearchState(vehicle=cfg.vehicle, position=position, channels=inputs.channels,
                            found=frozenset(self.found), airframe=cfg.airframe, fence=cfg.fence, alt_m=cfg.alt_m,
                            alt_min_m=cfg.alt_min_m, alt_max_m=cfg.alt_max_m, time_left_s=time_left_s,
                            found_radius_m=cfg.found_radius_m, refine=all_found, wind_en=self._wind_en,
                            commanded=self._commanded(guided))
        return self._search_step(state, now, current, guided, guided_now)

    def _search_step(self, state: SearchState, now: int, current: int | None, guided: str | None,
                     guided_now: Callable[[], bool] | None) -> Step:
        """The strategy's decision on `state`, through the fence and altitude gate, then the GUIDED gate: the step's
        plan and, engaged and in GUIDED, its command."""
        cfg = self.config
        position = state.position
        try:
            decision = self.choose(state, now)
            waypoints = tuple(decision.waypoints)[:MAX_WAYPOINTS]
        except Exception as exc:  # a strategy bug holds the aircraft where it is; it never crashes the service
            self.count("strategy_errors")
            return self._plan(now, "holding", (), current, reason=f"strategy error: {type(exc).__name__}: {exc}"[:256])
        if decision.channel is not None:
            self._search_channel = decision.channel
        channel = decision.channel
        radius = self._radius(state.channels, channel)
        if not waypoints:
            return self._plan(now, "engaged" if cfg.engage and guided is None else
                              ("advisory" if not cfg.engage else "holding"), (), channel, radius, decision,
                              reason=decision.reason or "no waypoint")
        refusal = safety.path_reason(position, waypoints, cfg.fence, cfg.alt_min_m, cfg.alt_max_m, cfg.airframe,
                                     self._wind_en)
        if refusal is not None:
            self.refused += len(waypoints)
            self.count("refused_plans")
            return self._plan(now, "refused", (), channel, radius, decision, reason=refusal)
        if not cfg.engage:
            return self._plan(now, "advisory", waypoints, channel, radius, decision, reason=decision.reason)
        if guided is not None:
            self.count("holding_steps")
            return self._plan(now, "holding", waypoints, channel, radius, decision, reason=guided)
        command = self._maybe_command(now, waypoints[0], channel, decision.speed_mps, guided_now)
        if self._withheld:
            return self._plan(now, "holding", waypoints, channel, radius, decision, reason="autopilot left GUIDED")
        return self._plan(now, "engaged", waypoints, channel, radius, decision, reason=decision.reason,
                          command=command)

    def stale_plan(self, now_ns: int, reason: str) -> GuidancePlan:
        """A `stale` plan when nothing arrives at all (the service's watchdog): no step, no command."""
        self.count("stale_steps")
        return self._plan(now_ns, "stale", (), self._current({}), reason=reason).plan

    # -- pieces ----------------------------------------------------------------------------------------------------
    def _update_found(self, channels: Mapping[int, ChannelView]) -> list[int]:
        """Channels found by this step's estimates (the module docstring's rule); each new estimate counted once."""
        newly = []
        r = self.config.found_radius_m
        for ch in sorted(channels):
            est = channels[ch].estimate
            if ch in self.found or est is None:
                continue
            prev = self._streak.get(ch)
            if prev is not None and prev[1] == est.t_ns:
                continue  # the estimate already counted at an earlier step
            ok = is_found(est, r)
            if not ok:
                self._streak[ch] = (0, est.t_ns, est.lat, est.lon)
                continue
            run = 1
            if prev is not None and prev[0] > 0 and float(geodesic_distance_m(prev[2], prev[3], est.lat, est.lon)) <= r:
                run = prev[0] + 1
            self._streak[ch] = (run, est.t_ns, est.lat, est.lon)
            if run >= CONFIRM_ESTIMATES:
                self.found.add(ch)
                newly.append(ch)
        return newly

    def _commanded(self, guided: str | None) -> Waypoint | None:
        """The point the autopilot flies to on the planner's command: accepted, and still in GUIDED (else None)."""
        t = self._last_target
        if t is None or guided is not None or not self._was_guided or not self._last_ack_ok:
            return None
        return Waypoint(t.lat, t.lon, t.rel_alt_m, t.loiter_radius_m)

    def _current(self, channels: Mapping[int, ChannelView]) -> int | None:
        if self._search_channel is not None and self._search_channel not in self.found:
            return self._search_channel
        return None

    @staticmethod
    def _radius(channels: Mapping[int, ChannelView], channel: int | None) -> float | None:
        view = channels.get(channel) if channel is not None else None
        return view.estimate.radius95_m if view is not None and view.estimate is not None else None

    def _handback_point(self, inputs: Inputs, position: VehiclePosition, now: int) -> Waypoint | None:
        """Where to hold at the end: over the last found (else the searched) channel's estimate, else over the
        aircraft itself; None when neither path passes the gate. An estimate refused only for the aircraft's momentum
        (it passes at rest) is kept, not ready, for HANDBACK_WAIT_S: the aircraft flies on to its last target, inside,
        and slows; sets _handback_ready."""
        cfg = self.config
        radius = cfg.airframe.loiter_radius_m
        self._handback_ready = False

        def gate(wp: Waypoint, at: VehiclePosition) -> bool:
            return safety.path_reason(at, (wp,), cfg.fence, cfg.alt_min_m, cfg.alt_max_m, cfg.airframe,
                                      self._wind_en) is None

        order = [self._search_channel] if self._search_channel is not None else []
        order += sorted(self.found, reverse=True)
        for ch in order:
            view = inputs.channels.get(ch) if ch is not None else None
            if view is not None and view.estimate is not None:
                wp = Waypoint(view.estimate.lat, view.estimate.lon, cfg.alt_m, radius)
                if gate(wp, position):
                    self._handback_ready = True
                    return wp
                at_rest = msgspec.structs.replace(position, vn_mps=0.0, ve_mps=0.0)
                if gate(wp, at_rest) and (now - self._done_ns) < HANDBACK_WAIT_S * NS:
                    return wp
                break
        here = Waypoint(position.lat, position.lon, cfg.alt_m, radius)
        if gate(here, position):
            self._handback_ready = True
            return here
        self.count("handback_refused")
        return None

    def _done_step(self, now: int, position: VehiclePosition, inputs: Inputs, guided: str | None,
                   guided_now: Callable[[], bool] | None) -> Step:
        wps = (self._handback,) if self._handback is not None else ()
        reason = self._done_reason or "done"
        command = None
        if self.config.engage and not self._handback_sent:
            if guided is not None:
                self._handback_sent = True  # the pilot has it (not GUIDED): the planner gives nothing more
            elif not self._handback_ready:
                self._handback = self._handback_point(inputs, position, now)  # waiting for the turn to pass the gate
                wps = (self._handback,) if self._handback is not None else ()
            if not self._handback_sent and self._handback is not None and self._handback_ready:
                command = self._maybe_command(now, self._handback, None, None, guided_now, force=True)
                if command is not None:
                    self._handback_sent = True
        reason += "; holding over the last estimate" if wps else "; no hold point passes the fence"
        return self._plan(now, "done", wps, None, None, reason=reason, command=command)

    def _maybe_command(self, now: int, wp: Waypoint, channel: int | None, speed_mps: float | None,
                       guided_now: Callable[[], bool] | None, force: bool = False) -> GuidanceCommand | None:
        self._withheld = False
        target = _Target(wp.lat, wp.lon, wp.rel_alt_m, safety.loiter_radius_m(wp, self.config.airframe))
        if not force and self._was_guided and self._last_ack_ok and self._last_target is not None \
                and not _moved(self._last_target, target):
            return None  # the autopilot already flies there
        if safety.interval_reason(now, self._last_command_ns, self.config.min_command_interval_s) is not None:
            self.count("commands_held_interval")
            return None
        if guided_now is not None and not guided_now():
            self.count("commands_withheld_mode")  # the pilot switched out while this step was planned
            self._was_guided = False
            self._withheld = True
            return None
        self.seq += 1
        self.commands_sent += 1
        self._last_command_ns = now
        self._last_target = target
        self._last_ack_ok = True
        self._was_guided = True
        speed = speed_mps if speed_mps is not None else self.config.airframe.cruise_mps
        return GuidanceCommand(t_ns=now, vehicle=self.config.vehicle, seq=self.seq, lat=wp.lat, lon=wp.lon,
                               rel_alt_m=wp.rel_alt_m, loiter_radius_m=target.loiter_radius_m, speed_mps=speed,
                               channel=channel)

    def _plan(self, now: int, state: str, waypoints: tuple[Waypoint, ...], channel: int | None,
              radius: float | None = None, decision: Decision | None = None, reason: str | None = None,
              command: GuidanceCommand | None = None) -> Step:
        self.count(f"plans_{state}")
        gain = decision.information_gain if decision is not None else None
        pred = decision.predicted_radius95_m if decision is not None else None
        wind = self._wind_en if self.config.airframe.min_turn_radius_m > 0.0 else None
        plan = GuidancePlan(
            t_ns=now, vehicle=self.config.vehicle, state=state, waypoints=waypoints, channel=channel,
            radius95_m=_finite_nonneg(radius), predicted_radius95_m=_finite_nonneg(pred),
            information_gain=gain if gain is not None and math.isfinite(gain) else None,
            found=tuple(sorted(self.found)), reason=(reason or None) and reason[:256], refused=self.refused,
            commands_sent=self.commands_sent, wind_e_mps=None if wind is None else round(wind[0], 2),
            wind_n_mps=None if wind is None else round(wind[1], 2))
        return Step(plan, command)


def _finite_nonneg(v: float | None) -> float | None:
    return float(v) if v is not None and math.isfinite(v) and v >= 0 else None


def _moved(a: _Target, b: _Target) -> bool:
    dist = float(geodesic_distance_m(a.lat, a.lon, b.lat, b.lon))
    return (dist > RETARGET_M or abs(a.rel_alt_m - b.rel_alt_m) > RETARGET_ALT_M
            or a.loiter_radius_m != b.loiter_radius_m)

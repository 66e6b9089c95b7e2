"""The planner's state machine (machine.py) driven with plain inputs at chosen source times and a scripted strategy:
advisory never commands; engaged commands only in GUIDED, at most once per interval, only paths inside the fence;
stale data stops commands; found, the next channel, the hand-back; resume; replay gives the same plans."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field

import pytest

from rssiloc.schemas.messages import (
    AutopilotState,
    Estimate,
    GuidanceAck,
    GuidanceCommand,
    GuidancePlan,
    VehiclePosition,
    Waypoint,
)
from rssiloc.services.planner.machine import HANDBACK_WAIT_S, Inputs, Planner, PlannerConfig
from rssiloc.services.planner.search_state import ChannelView, Decision, SampleTrack, SearchState
from rssiloc.services.runtime.airframes import MULTIROTOR
from rssiloc.services.runtime.geo.fence import Fence, parse_fence
from rssiloc.services.runtime.geo.frame import LocalFrame

NS = 1_000_000_000
T0 = 1_700_000_000 * NS
FRAME = LocalFrame(52.1, 5.2)


def fence() -> Fence:
    lat, lon = FRAME.to_geodetic([-500, 500, 500, -500, -500], [-500, -500, 500, 500, -500])
    return parse_fence({"type": "Polygon", "coordinates": [[[float(o), float(a)] for a, o in zip(lat, lon,
                                                                                             strict=True)]]})


FENCE = fence()


def wp(x: float, y: float, alt: float = 40.0) -> Waypoint:
    lat, lon = FRAME.to_geodetic([x], [y])
    return Waypoint(float(lat[0]), float(lon[0]), alt, 0.0)


def estimate(t_ns: int, channel: int = 0, r95: float = 80.0, x: float = 100.0) -> Estimate:
    target = wp(x, 100)
    return Estimate(t_ns=t_ns, vehicle="v1", channel=channel, site="onboard", method="ml", lat=target.lat,
                    lon=target.lon, n_samples=100, cov_ee_m2=(r95 / 2.45) ** 2, cov_en_m2=0.0,
                    cov_nn_m2=(r95 / 2.45) ** 2, radius95_m=r95)


@dataclass
class Script:
    """A strategy that flies to `target(t_s)` (x, y metres) for the first unfound channel."""

    target: Callable[[float], tuple[float, float]] = lambda t: (200.0 + 10 * (t % 20), 0.0)
    fail: bool = False
    calls: list[SearchState] = field(default_factory=list)

    def __call__(self, state: SearchState, now_ns: int) -> Decision:
        self.calls.append(state)
        if self.fail:
            raise RuntimeError("boom")
        left = sorted(set(state.channels) - state.found)
        x, y = self.target((now_ns - T0) / NS)
        return Decision([wp(x, y)], left[0] if left else None, predicted_radius95_m=30.0, information_gain=1.5,
                        reason="scripted")


@dataclass
class World:
    """The inputs at each second: a position at the origin, a heartbeat (GUIDED or not), estimates per channel."""

    guided: Callable[[float], bool] = lambda t: True
    estimates: dict[int, Callable[[float], Estimate | None]] = field(
        default_factory=lambda: {0: lambda t: estimate(T0 + int(t * NS) - NS)})
    position_age_s: Callable[[float], float] = lambda t: 0.0
    where: Callable[[float], tuple[float, float, float]] = lambda t: (0.0, 0.0, 0.0)  # x, y m, north velocity m/s

    def inputs(self, t_s: float) -> Inputs:
        now = T0 + int(t_s * NS)
        x, y, vn = self.where(t_s)
        here = wp(x, y)
        pos = VehiclePosition(now - int(self.position_age_s(t_s) * NS), "v1", here.lat, here.lon, 50.0, 40.0,
                              vn_mps=vn)
        g = self.guided(t_s)
        ap = AutopilotState(now, "v1", 3, 2, 217, 4 if g else 5, "GUIDED" if g else "LOITER", g, True)
        chans = {ch: ChannelView(ch, f(t_s), None, SampleTrack.empty()) for ch, f in self.estimates.items()}
        return Inputs(now, pos, ap, chans, first_sample_ns=T0)


def config(**kw: object) -> PlannerConfig:
    base: dict[str, object] = {"vehicle": "v1", "fence": FENCE, "airframe": MULTIROTOR, "alt_m": 40.0,
                               "alt_min_m": 30.0, "alt_max_m": 50.0, "engage": True}
    base.update(kw)
    return PlannerConfig(**base)  # type: ignore[arg-type]


def fly(planner: Planner, world: World, seconds: float, step_s: float = 1.0, start_s: float = 0.0,
        guided_now: Callable[[float], bool] | None = None) -> list[tuple[float, GuidancePlan, GuidanceCommand | None]]:
    out = []
    n = round(seconds / step_s)
    for k in range(n):
        t = start_s + k * step_s
        check = (lambda t=t: guided_now(t)) if guided_now is not None else None
        s = planner.step(world.inputs(t), check)
        out.append((t, s.plan, s.command))
    return out


def commands(run: list[tuple[float, GuidancePlan, GuidanceCommand | None]]) -> list[GuidanceCommand]:
    return [c for _t, _p, c in run if c is not None]


def test_advisory_plans_and_never_commands() -> None:
    planner = Planner(config(engage=False), Script())
    run = fly(planner, World(), 20)
    assert commands(run) == []
    assert {p.state for _t, p, _c in run} == {"advisory"}
    p = run[-1][1]
    assert p.waypoints and p.channel == 0 and p.radius95_m == 80.0 and p.predicted_radius95_m == 30.0
    assert p.information_gain == 1.5 and p.commands_sent == 0 and p.t_ns == T0 + 19 * NS


def test_engaged_commands_only_in_guided_at_the_interval() -> None:
    planner = Planner(config(min_command_interval_s=2.0), Script())
    world = World(guided=lambda t: 10 <= t < 30)
    run = fly(planner, world, 40, step_s=0.5)
    cmds = commands(run)
    assert cmds, "no command in GUIDED"
    times = [(c.t_ns - T0) / NS for c in cmds]
    assert all(10 <= t < 30 for t in times), times
    assert all(b - a >= 2.0 for a, b in itertools.pairwise(times)), times  # the interval
    assert [c.seq for c in cmds] == list(range(1, len(cmds) + 1))
    states = {t: p.state for t, p, _c in run}
    assert states[5.0] == "holding" and states[15.0] == "engaged" and states[35.0] == "holding"
    assert run[-1][1].commands_sent == len(cmds)


def test_switch_out_between_snapshot_and_publish_withholds() -> None:
    """The service asks again just before it publishes: a heartbeat newer than the step's inputs stops it."""
    planner = Planner(config(), Script())
    run = fly(planner, World(), 10, guided_now=lambda t: t < 4)
    assert max((c.t_ns - T0) / NS for c in commands(run)) < 4
    assert {p.state for t, p, _c in run if t >= 4} == {"holding"}
    assert planner.counts["commands_withheld_mode"] >= 1


def test_same_target_is_not_sent_again_until_it_moves_or_guided_again() -> None:
    planner = Planner(config(), Script(target=lambda t: (200.0, 0.0)))
    world = World(guided=lambda t: not 10 <= t < 12)
    cmds = commands(fly(planner, world, 20))
    assert [(c.t_ns - T0) // NS for c in cmds] == [0, 12]  # once, and again after the pilot re-entered GUIDED


def test_rejected_ack_sends_again() -> None:
    planner = Planner(config(), Script(target=lambda t: (200.0, 0.0)))
    world = World()
    first = commands(fly(planner, world, 3))
    assert len(first) == 1
    planner.on_ack(GuidanceAck(T0 + 3 * NS, "v1", first[0].seq, "rejected", "mission-item", 1))
    again = commands(fly(planner, world, 3, start_s=3))
    assert len(again) == 1 and again[0].seq == 2
    assert planner.counts["acks_rejected"] == 1


def test_outside_fence_is_refused_never_sent_never_published() -> None:
    planner = Planner(config(), Script(target=lambda t: (200.0 + 50 * t, 0.0)))  # leaves the 500 m box at t = 6
    run = fly(planner, World(), 12)
    for t, p, c in run:
        if t > 5.9:
            assert p.state == "refused" and p.waypoints == () and c is None
            assert p.reason is not None and "outside the fence" in p.reason
    for c in commands(run):
        assert FENCE.contains_point(c.lat, c.lon, MULTIROTOR.fence_margin_m)
    assert run[-1][1].refused == 6  # one waypoint per refused step


def test_altitude_band_refused() -> None:
    planner = Planner(config(alt_min_m=45.0), Script())
    run = fly(planner, World(), 3)
    assert commands(run) == [] and {p.state for _t, p, _c in run} == {"refused"}


def test_stale_positions_and_estimates_stop_commands() -> None:
    world = World(position_age_s=lambda t: 5.0 if 10 <= t < 20 else 0.0,
                  estimates={0: lambda t: estimate(T0 + int(min(t, 40.0) * NS))})  # the estimator stops at 40 s
    planner = Planner(config(), Script())
    run = fly(planner, world, 120, step_s=2.0)
    sent = [(c.t_ns - T0) / NS for c in commands(run)]
    assert sent and not [t for t in sent if 10 <= t < 20 or t > 100]
    states = {t: p.state for t, p, _c in run}
    assert states[12.0] == "stale" and states[30.0] == "engaged" and states[102.0] == "stale"
    reasons = {t: p.reason for t, p, _c in run}
    assert "position" in (reasons[12.0] or "") and "estimate" in (reasons[102.0] or "")


def test_found_next_channel_then_hand_back_once() -> None:
    r0 = lambda t: 80.0 if t < 10 else 15.0  # noqa: E731
    r1 = lambda t: 60.0 if t < 20 else 12.0  # noqa: E731
    world = World(estimates={0: lambda t: estimate(T0 + int(t * NS), 0, r0(t), x=100.0),
                             1: lambda t: estimate(T0 + int(t * NS), 1, r1(t), x=-200.0)})
    script = Script()
    planner = Planner(config(), script)
    run = fly(planner, world, 40)
    states = {t: p.state for t, p, _c in run}
    # found on the second qualifying estimate in a row (CONFIRM_ESTIMATES): one a second here
    assert states[10.0] == "engaged" and states[11.0] == "found" and states[21.0] == "found"
    assert states[22.0] == "done" and states[39.0] == "done"
    channels = {t: p.channel for t, p, _c in run}
    assert channels[5.0] == 0 and channels[15.0] == 1
    assert run[11][1].found == (0,) and run[-1][1].found == (0, 1)
    after = [c for t, _p, c in run if c is not None and t >= 21]
    assert len(after) == 1  # the hand-back, and nothing more
    hold = after[0]
    est1 = estimate(T0, 1, 12.0, x=-200.0)
    assert (hold.lat, hold.lon, hold.rel_alt_m) == pytest.approx((est1.lat, est1.lon, 40.0))
    assert run[-1][1].waypoints[0].lat == pytest.approx(est1.lat)
    assert all(s.found >= {0} for s in script.calls[11:])  # the strategy is told what is found


def test_time_budget_hands_back() -> None:
    planner = Planner(config(time_budget_s=10.0), Script())
    run = fly(planner, World(), 15)
    assert {p.state for t, p, _c in run if t >= 10} == {"done"}
    late = [c for t, _p, c in run if c is not None and t >= 10]
    assert len(late) == 1 and late[0].lat == pytest.approx(estimate(T0).lat)
    assert "time budget" in (run[-1][1].reason or "")


def test_hand_back_outside_fence_holds_at_the_aircraft() -> None:
    world = World(estimates={0: lambda t: estimate(T0 + int(t * NS), 0, 10.0, x=900.0)})  # found, outside the box
    planner = Planner(config(), Script())
    run = fly(planner, world, 5)
    hold = [c for t, _p, c in run if c is not None and t >= 1]  # found at 1 s, on the second estimate
    here = wp(0, 0)
    assert len(hold) == 1 and (hold[0].lat, hold[0].lon) == pytest.approx((here.lat, here.lon))


def test_strategy_error_holds() -> None:
    planner = Planner(config(), Script(fail=True))
    run = fly(planner, World(), 3)
    assert commands(run) == [] and {p.state for _t, p, _c in run} == {"holding"}
    assert planner.counts["strategy_errors"] == 3 and "boom" in (run[0][1].reason or "")


def test_resume_from_previous_plan() -> None:
    first = Planner(config(), Script())
    run = fly(first, World(), 6)
    last = run[-1][1]
    assert last.commands_sent >= 2
    second = Planner(config(), Script())
    second.resume(last)
    cmds = commands(fly(second, World(), 4, start_s=6))
    assert cmds and cmds[0].seq == last.commands_sent + 1
    done = GuidancePlan(T0, "v1", "done", (wp(0, 0),), found=(0,), commands_sent=7)
    third = Planner(config(), Script())
    third.resume(done)
    run3 = fly(third, World(), 5, start_s=10)
    assert commands(run3) == [] and {p.state for _t, p, _c in run3} == {"done"} and run3[0][1].found == (0,)


def test_replay_reproduces_the_plans() -> None:
    world = World(guided=lambda t: t >= 3)
    a = fly(Planner(config(), Script()), world, 15, step_s=0.5)
    b = fly(Planner(config(), Script()), world, 15, step_s=0.5)
    assert [(p, c) for _t, p, c in a] == [(p, c) for _t, p, c in b]


def test_after_found_refine_flies_on_until_the_budget_then_hands_back() -> None:
    """--after-found refine: every channel found is announced (found), then the plans stay engaged (the strategy
    asked to refine) until the time budget, and only then the one hand-back."""
    world = World(estimates={0: lambda t: estimate(T0 + int(t * NS), 0, 80.0 if t < 10 else 15.0)})
    script = Script()
    planner = Planner(config(after_found="refine", time_budget_s=30.0), script)
    run = fly(planner, world, 40)
    states = {t: p.state for t, p, _c in run}
    assert states[11.0] == "found" and states[20.0] == "engaged" and states[29.0] == "engaged"
    assert states[31.0] == "done" and "time budget" in (run[-1][1].reason or "")
    assert all(s.refine for s in script.calls if s.found == frozenset({0}))
    assert not any(s.refine for s in script.calls if not s.found)
    refining = [c for t, _p, c in run if c is not None and 11 < t < 30]
    assert refining  # it went on commanding while refining
    late = [c for t, _p, c in run if c is not None and t >= 30]
    assert len(late) == 1  # the hand-back, and nothing more
    with pytest.raises(ValueError, match="after_found"):
        config(after_found="rtl")


def test_found_takes_two_agreeing_estimates_in_a_row() -> None:
    """One confident estimate is not enough (ml's first fits can be confidently wrong): found needs CONFIRM_ESTIMATES
    qualifying estimates in a row, each within the found radius of the one before; the same estimate seen at two
    steps counts once."""
    # t < 10: r95 80; 10: a confident fix at x = 100; 11: confident but 150 m away; 12, 13: confident at x = 250
    def est(t: float) -> Estimate:
        r95 = 80.0 if t < 10 else 15.0
        x = 100.0 if t < 11 else 250.0 if t >= 12 else 400.0
        return estimate(T0 + int(t * NS), 0, r95, x=x)

    planner = Planner(config(), Script())
    states = {t: p.state for t, p, _c in fly(planner, World(estimates={0: est}), 15)}
    assert [states[t] for t in (10.0, 11.0, 12.0, 13.0)] == ["engaged", "engaged", "engaged", "found"]
    # an estimate published once and seen at several steps: never confirms itself
    once = estimate(T0, 0, 15.0)
    again = Planner(config(), Script())
    assert {p.state for _t, p, _c in fly(again, World(estimates={0: lambda t: once}), 20)} == {"engaged"}


def test_hand_back_waits_for_a_fast_multirotor_to_turn_inside() -> None:
    """At the hand-back a multirotor racing north 40 m from the fence could not turn to the estimate inside it: the
    planner waits (the aircraft flies on to its last target and slows) and holds over the estimate once the turn
    passes the gate; only past HANDBACK_WAIT_S would it hold where the aircraft is instead."""
    world = World(where=lambda t: (0.0, 460.0, 12.0 if t < 8 else 0.0))
    planner = Planner(config(time_budget_s=5.0), Script())
    run = fly(planner, world, 12)
    late = [(t, c) for t, _p, c in run if c is not None and t >= 5]
    assert len(late) == 1 and late[0][0] == 8.0, late  # not while it races north; at once when it can turn
    est = estimate(T0)
    assert (late[0][1].lat, late[0][1].lon) == pytest.approx((est.lat, est.lon))
    assert {p.state for t, p, _c in run if t >= 5} == {"done"}
    assert all(p.waypoints for t, p, _c in run if t >= 5)  # the pending hold point is in the plans meanwhile
    # never able to turn: after the wait it holds where the aircraft is
    racing = World(where=lambda t: (0.0, 460.0, 12.0))
    run = fly(Planner(config(time_budget_s=5.0), Script()), racing, 5 + HANDBACK_WAIT_S + 3)
    late = [(t, c) for t, _p, c in run if c is not None and t >= 5]
    assert len(late) <= 1 and all(t >= 5 + HANDBACK_WAIT_S for t, _c in late), late


def test_the_strategy_sees_the_point_commanded_while_guided_and_accepted() -> None:
    """SearchState.commanded: the accepted command's point in GUIDED; None before any, out of GUIDED, or rejected."""
    script = Script(target=lambda t: (200.0, 0.0))
    planner = Planner(config(), script)
    first = commands(fly(planner, World(guided=lambda t: not 5 <= t < 7), 10))
    assert script.calls[0].commanded is None
    seen = script.calls[1].commanded
    assert seen is not None and (seen.lat, seen.lon, seen.rel_alt_m) == (first[0].lat, first[0].lon, 40.0)
    # out of GUIDED at 5 and 6; at 7 GUIDED again and re-sent after the step: seen from 8 on
    assert [c.commanded is None for c in script.calls[5:9]] == [True, True, True, False]
    planner.on_ack(GuidanceAck(T0 + 10 * NS, "v1", first[-1].seq, "rejected", "mission-item", 1))
    fly(planner, World(), 1, start_s=10)
    assert script.calls[-1].commanded is None
    advisory = Script(target=lambda t: (200.0, 0.0))
    fly(Planner(config(engage=False), advisory), World(), 3)
    assert all(c.commanded is None for c in advisory.calls)

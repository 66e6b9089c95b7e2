"""`rssiloc planner` as a real process on a loopback router, fed by the test's own publisher at a source time the test
sets (each second: a heartbeat, five positions, a sample, estimates; the next second only once the planner has
planned this one): advisory publishes plans and never a command; --engage commands only in GUIDED, stops at the
heartbeat that reports a switch out, never sends or publishes a waypoint outside the fence, stops on stale estimates;
a restarted planner resumes from the bus (the estimates' and samples' history)."""

from __future__ import annotations

import functools
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from rssiloc.schemas import keys
from rssiloc.schemas.messages import (
    AutopilotState,
    Estimate,
    GuidanceCommand,
    GuidancePlan,
    RssiSample,
    ServiceStatus,
    VehiclePosition,
)
from rssiloc.services.runtime.airframes import FIXED_WING, MULTIROTOR
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.geo.fence import Fence, load_fence
from rssiloc.services.runtime.geo.frame import LocalFrame
from tests.harness import LocalBus, Proc, Waiter, wait_until

NS = 1_000_000_000
T0 = 1_750_000_000 * NS
V = "v7"
FRAME = LocalFrame(47.39, 8.54)
HALF = 300.0  # the fence: a 600 m square about FRAME's centre
SPEED = 8.0  # the fed aircraft flies to the last command at this speed, m/s


def write_fence(path: Path) -> Fence:
    lat, lon = FRAME.to_geodetic([-HALF, HALF, HALF, -HALF, -HALF], [-HALF, -HALF, HALF, HALF, -HALF])
    ring = [[float(o), float(a)] for a, o in zip(lat, lon, strict=True)]
    path.write_text(json.dumps({"type": "Feature", "properties": {"name": "test box"},
                                "geometry": {"type": "Polygon", "coordinates": [ring]}}))
    return load_fence(path)


def geo(x: float, y: float) -> tuple[float, float]:
    lat, lon = FRAME.to_geodetic([x], [y])
    return float(lat[0]), float(lon[0])


def estimate(t_ns: int, channel: int, r95: float, x: float = 80.0, y: float = 120.0) -> Estimate:
    lat, lon = geo(x, y)
    var = (r95 / 2.45) ** 2  # a round 95% circle: r95 = sqrt(chi2_2(0.95)) sigma
    return Estimate(t_ns=t_ns, vehicle=V, channel=channel, site="onboard", method="ml", lat=lat, lon=lon,
                    n_samples=120, cov_ee_m2=var, cov_en_m2=0.0, cov_nn_m2=var, radius95_m=r95, p0_dbm=-40.0,
                    d0_m=100.0, n=2.2)


def matched(pub: object) -> bool:
    """Whether a subscriber matches the publisher `pub`."""
    return bool(getattr(getattr(pub, "matching_status", None), "matching", False))


@dataclass
class Feed:
    """The test's publisher and listener: a vehicle that flies to the planner's last command."""

    bus: LocalBus
    x: float = -150.0
    y: float = -150.0
    me: Bus = field(init=False)
    plans: Waiter = field(default_factory=Waiter)
    commands: Waiter = field(default_factory=Waiter)

    def __post_init__(self) -> None:
        self.me = Bus(self.bus.session)
        self.me.subscribe(keys.guidance_plan(V), GuidancePlan, self.plans, history=False)
        self.me.subscribe(keys.guidance_command(V), GuidanceCommand, self.commands)

    def prime(self, timeout: float = 10.0) -> None:
        """Declare the live-only publishers and wait until they match the planner's subscribers: a client's first
        puts on a new publisher can go out before the router has told it who listens (those would be lost)."""
        for key, cls in ((keys.autopilot(V), AutopilotState), (keys.position(V), VehiclePosition)):
            pub = self.me.declare_publisher(key, cls)
            wait_until(functools.partial(matched, pub), timeout, f"no subscriber matched {key}")

    def plan_list(self) -> list[GuidancePlan]:
        with self.plans.cond:
            return [m for _k, m in self.plans.items]

    def command_list(self) -> list[GuidanceCommand]:
        with self.commands.cond:
            return [m for _k, m in self.commands.items]

    def second(self, t_s: int, guided: bool = True, estimates: tuple[Estimate, ...] = (), planner: Proc | None = None,
               timeout: float = 20.0) -> GuidancePlan:
        """Publish source second t_s and wait for the planner's plan of it."""
        t = T0 + t_s * NS
        mode = ("GUIDED", 4) if guided else ("LOITER", 5)
        self.me.publish(keys.autopilot(V), AutopilotState(t, V, 3, 2, 217, mode[1], mode[0], guided, True))
        for est in estimates:
            self.me.publish(keys.estimate(V, est.channel, "onboard"), est)
        cmds = self.command_list()
        for k in range(5):
            if cmds and guided:
                tx, ty = FRAME.to_local([cmds[-1].lat], [cmds[-1].lon])
                dx, dy = float(tx[0]) - self.x, float(ty[0]) - self.y
                d = math.hypot(dx, dy)
                step = min(d, SPEED * 0.2)
                if d > 0:
                    self.x, self.y = self.x + dx / d * step, self.y + dy / d * step
            lat, lon = geo(self.x, self.y)
            self.me.publish(keys.position(V), VehiclePosition(t + k * NS // 5, V, lat, lon, 440.0, 40.0))
        lat, lon = geo(self.x, self.y)
        self.me.publish(keys.rssi(V, 0), RssiSample(t, V, 0, lat, lon, 440.0, 40.0, -70.0))
        got = self.plans.wait(lambda: any(p.t_ns >= t for _k, p in self.plans.items), timeout)
        assert got, f"no plan for second {t_s}\n{planner.log()[-3000:] if planner else ''}"
        return next(p for p in self.plan_list() if p.t_ns >= t)


def start_planner(bus: LocalBus, fence_path: Path, *flags: str, name: str = "planner") -> Proc:
    proc = bus.start(name, "rssiloc.services.planner", "--vehicle", V, "--fence", str(fence_path), "--airframe",
                     "multirotor", "--alt-m", "40", "--log-level", "DEBUG", *flags)
    bus.wait_alive("planner", proc=proc)
    return proc


def inside(fence: Fence, lat: float, lon: float) -> bool:
    return fence.contains_point(lat, lon, MULTIROTOR.fence_margin_m - 0.01)


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_advisory_publishes_plans_and_no_command(bus: LocalBus, tmp_path: Path) -> None:
    fence = write_fence(tmp_path / "fence.geojson")
    planner = start_planner(bus, tmp_path / "fence.geojson")  # advisory is the default
    feed = Feed(bus)
    feed.prime()
    for t in range(8):
        plan = feed.second(t, guided=True, estimates=(estimate(T0 + t * NS, 0, 80.0),), planner=planner)
    # what the strategy proposes is its own (a survey first, then information plans): here, that it proposes
    assert plan.state == "advisory" and plan.waypoints and plan.reason
    assert all(inside(fence, w.lat, w.lon) for p in feed.plan_list() for w in p.waypoints)
    # the aircraft outside the fence: every path refused, no waypoint published
    feed.x = HALF + 50.0
    for t in range(8, 13):
        plan = feed.second(t, estimates=(estimate(T0 + t * NS, 0, 80.0),), planner=planner)
    assert plan.state == "refused" and plan.waypoints == () and "outside the fence" in (plan.reason or "")
    assert feed.command_list() == []
    # the planner's status counts it all (every STATUS_PERIOD_S of wall time)
    status = Waiter()
    feed.me.subscribe(keys.status(V, "planner"), ServiceStatus, status)
    refusals = lambda: any(m.counters.get("rejected_unsafe_path", 0) >= 3 for _k, m in status.items)  # noqa: E731
    assert status.wait(refusals, 15), status.items
    counters = status.items[-1][1].counters
    assert counters["plans_advisory"] >= 6 and counters["commands_sent"] == 0 and counters["plans_published"] >= 13
    assert planner.stop() == 0


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_engage_guided_only_fence_switch_out_and_stale(bus: LocalBus, tmp_path: Path) -> None:
    fence = write_fence(tmp_path / "fence.geojson")
    planner = start_planner(bus, tmp_path / "fence.geojson", "--engage", "--min-command-interval-s", "2")
    feed = Feed(bus)
    feed.prime()

    def est(t: int) -> tuple[Estimate, ...]:
        return (estimate(T0 + t * NS, 0, 80.0),)

    states = {t: feed.second(t, guided=False, estimates=est(t), planner=planner).state for t in range(4)}
    # the first step comes with the first heartbeat, maybe before any position ("stale: no position yet")
    assert states[0] in ("stale", "holding") and {states[t] for t in (1, 2, 3)} == {"holding"}
    assert feed.command_list() == []
    for t in range(4, 15):  # the pilot switches to GUIDED at 4 s
        states[t] = feed.second(t, estimates=est(t), planner=planner).state
    sent = feed.command_list()
    assert sent and states[14] == "engaged", (states, planner.log()[-3000:])
    assert all(c.t_ns >= T0 + 4 * NS for c in sent)
    # the pilot switches out at 15 s: the heartbeat that says so is the last word
    for t in range(15, 20):
        states[t] = feed.second(t, guided=False, estimates=est(t), planner=planner).state
    # the step at 15.0 s may come on another key's thread before the heartbeat's (each subscriber has its own): it
    # still plans on the GUIDED one before it, and asks again just before publishing; from then on, nothing
    assert not [c for c in feed.command_list() if c.t_ns >= T0 + 16 * NS]  # within 1 s of the switch
    assert {states[t] for t in range(16, 20)} == {"holding"}
    for t in range(20, 26):  # back in GUIDED: commands again
        states[t] = feed.second(t, estimates=est(t), planner=planner).state
    assert [c for c in feed.command_list() if c.t_ns >= T0 + 20 * NS]
    # the estimator goes quiet at 25 s: from 86 s the newest estimate is over 60 s old
    reasons = {}
    for t in range(86, 92):
        plan = feed.second(t, planner=planner)
        states[t], reasons[t] = plan.state, plan.reason or ""
    assert {states[t] for t in range(86, 92)} == {"stale"}
    assert all("estimate" in reasons[t] for t in range(87, 92)), reasons  # (86: the jump made the position old too)
    assert not [c for c in feed.command_list() if c.t_ns >= T0 + 86 * NS]
    # and whatever was sent or planned stayed inside the fence, commands at most one per 2 s, seq 1, 2, 3...
    cmds = feed.command_list()
    assert all(inside(fence, c.lat, c.lon) for c in cmds)
    assert all(inside(fence, w.lat, w.lon) for p in feed.plan_list() for w in p.waypoints)
    assert all(b.t_ns - a.t_ns >= 2 * NS for a, b in itertools.pairwise(cmds))
    assert [c.seq for c in cmds] == list(range(1, len(cmds) + 1))
    assert feed.plan_list()[-1].commands_sent == len(cmds)
    # then the link goes quiet: no input at all, the source clock stops; a `stale` plan says so (watchdog, 1 Hz)
    assert feed.plans.wait(lambda: any((p.reason or "").startswith("no input for") for _k, p in feed.plans.items), 10)
    assert feed.command_list() == cmds
    assert planner.stop() == 0


@pytest.mark.integration
@pytest.mark.timeout(150)
def test_restarted_planner_resumes_from_the_bus(bus: LocalBus, tmp_path: Path) -> None:
    write_fence(tmp_path / "fence.geojson")
    flags = ("--engage", "--time-budget-s", "30")
    first = start_planner(bus, tmp_path / "fence.geojson", *flags, name="planner-1")
    feed = Feed(bus)
    feed.prime()

    def est(t: int) -> tuple[Estimate, ...]:  # channel 0 found, channel 1 searched
        return estimate(T0 + t * NS, 0, 12.0), estimate(T0 + t * NS, 1, 90.0, x=-100.0, y=50.0)

    for t in range(6):
        plan = feed.second(t, estimates=est(t), planner=first)
    assert plan.found == (0,) and plan.state == "engaged"
    assert first.stop() == 0
    # a new planner, 20 s of source time later: it hears the estimates and the samples again from their publishers'
    # caches (the estimator's and ingest's, here the test's own), so channel 0 is still found and its time budget
    # still started at the first sample, 0 s: it hands back at 30 s, not 30 s after its own start
    second = start_planner(bus, tmp_path / "fence.geojson", *flags, name="planner-2")
    n_before = len(feed.plan_list())
    states = {}
    for t in range(20, 40):
        states[t] = feed.second(t, estimates=est(t), planner=second).state
    # its first step may come before its first position (stale); found takes two agreeing estimates in a row
    # (machine.CONFIRM_ESTIMATES): the cached one and the first new one (or, when its first step came before the
    # cached one arrived, the first two new ones), so channel 0 is found again within two steps
    fresh = next(p for p in feed.plan_list()[n_before:] if p.state != "stale")
    assert fresh.t_ns <= T0 + 21 * NS, fresh
    again = next(p for p in feed.plan_list()[n_before:] if p.found)
    assert again.found == (0,) and again.t_ns <= T0 + 22 * NS, again
    dones = [t for t, s in states.items() if s == "done"]
    assert dones, (states, second.log()[-3000:])
    done_at = dones[0]
    # 30 s from the first sample (a few steps' slack for a history that lands late on a loaded machine); from its
    # own start it would be 50 s
    assert states[25] == "engaged" and 30 <= done_at <= 33 and states[39] == "done", states
    assert len(feed.plan_list()) > n_before
    late = [c for c in feed.command_list() if c.t_ns >= T0 + done_at * NS]
    assert len(late) == 1, late  # the hand-back: hold over the last estimate, and nothing more
    assert second.stop() == 0



@pytest.mark.integration
@pytest.mark.timeout(120)
def test_fixed_wing_commands_loiter_circles_inside_the_fence(bus: LocalBus, tmp_path: Path) -> None:
    fence = write_fence(tmp_path / "fence.geojson")
    planner = bus.start("planner", "rssiloc.services.planner", "--vehicle", V, "--fence",
                        str(tmp_path / "fence.geojson"), "--airframe", "fixed-wing", "--alt-m", "80",
                        "--alt-min-m", "60", "--alt-max-m", "120", "--engage")
    bus.wait_alive("planner", proc=planner)
    feed = Feed(bus)
    feed.prime()
    for t in range(12):
        feed.second(t, estimates=(estimate(T0 + t * NS, 0, 80.0),), planner=planner)
    cmds = feed.command_list()
    assert cmds, planner.log()[-3000:]
    for c in cmds:  # ArduPlane circles every point it reaches: the whole circle, and its 20 m margin, inside
        assert c.loiter_radius_m == FIXED_WING.loiter_radius_m and 60.0 <= c.rel_alt_m <= 120.0
        assert fence.contains_circle(c.lat, c.lon, c.loiter_radius_m, FIXED_WING.fence_margin_m - 0.01)
    assert planner.stop() == 0


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_a_lone_wild_timestamp_freezes_nothing(bus: LocalBus, tmp_path: Path) -> None:
    """Issue 24 item 4: one position, autopilot state and sample dated a year ahead; the planner plans on, each next
    genuine second at once (it used to publish one stale plan, then nothing until restarted)."""
    write_fence(tmp_path / "fence.geojson")
    planner = start_planner(bus, tmp_path / "fence.geojson")
    feed = Feed(bus)
    feed.prime()
    for t in range(4):
        feed.second(t, estimates=(estimate(T0 + t * NS, 0, 80.0),), planner=planner)
    wild = T0 + 365 * 86_400 * NS
    lat, lon = geo(feed.x, feed.y)
    feed.me.publish(keys.position(V), VehiclePosition(wild, V, lat, lon, 440.0, 40.0))
    feed.me.publish(keys.autopilot(V), AutopilotState(wild, V, 3, 2, 217, 5, "LOITER", False, True))
    feed.me.publish(keys.rssi(V, 0), RssiSample(wild, V, 0, lat, lon, 440.0, 40.0, -70.0))
    for t in range(4, 8):
        plan = feed.second(t, estimates=(estimate(T0 + t * NS, 0, 80.0),), planner=planner)
        assert plan.t_ns < T0 + 60 * NS and plan.state == "advisory", plan  # genuine time, not the wild one's
    status = Waiter()
    feed.me.subscribe(keys.status(V, "planner"), ServiceStatus, status)
    assert status.wait(lambda: any(m.counters.get("wild_timestamps", 0) >= 3 for _k, m in status.items), 15)
    assert planner.stop() == 0

"""The fixed-wing's wind (planner/wind.py), its tracks in that wind (candidates.fixed_wing_paths) and the gate that
checks them (safety.path_reason): a turn at the fence drifts downwind, and the gate sees it."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from rssiloc.schemas.messages import VehiclePosition
from rssiloc.services.planner import candidates as cand
from rssiloc.services.planner import safety
from rssiloc.services.planner.machine import Inputs, Planner
from rssiloc.services.planner.wind import MAX_WIND_FRACTION, MIN_FIXES, WindEstimate, fit_wind
from rssiloc.services.runtime.airframes import FIXED_WING
from rssiloc.services.simulator.api import simulate
from tests.unit.test_planner_machine import T0, Script, World, config
from tests.unit.test_planner_safety import at, pos, square

NS = 1_000_000_000
WIND = (-2.5, 1.5)  # m/s east, north


def test_fit_recovers_wind_and_airspeed_from_a_turn() -> None:
    """A full circle at 18 m/s (the prior says 20) with 0.3 m/s velocity noise: seeded, 50 draws, every wind within
    0.25 m/s (the noise over 60 fixes is ~0.05 m/s per axis); the airspeed within 0.35 m/s (the prior, worth 5 of
    the 60 fixes, pulls it 2 x 5 / 65 = 0.15 m/s toward 20)."""
    rng = np.random.default_rng(7)
    yaw = np.linspace(0.0, 2.0 * math.pi, 60, endpoint=False)
    for _ in range(50):
        ve = 18.0 * np.sin(yaw) + WIND[0] + rng.normal(0.0, 0.3, yaw.size)
        vn = 18.0 * np.cos(yaw) + WIND[1] + rng.normal(0.0, 0.3, yaw.size)
        we, wn, air = fit_wind(ve, vn, yaw, 20.0)
        assert math.hypot(we - WIND[0], wn - WIND[1]) < 0.25
        assert abs(air - 18.0) < 0.35


def test_fit_on_a_straight_leg_finds_the_crosswind() -> None:
    """Heading north at cruise: the along-track wind and the airspeed cannot be told apart (the prior takes the
    airspeed as cruise); the crosswind is exact."""
    yaw = np.zeros(30)
    we, wn, air = fit_wind(np.full(30, WIND[0]), np.full(30, 20.0 + WIND[1]), yaw, 20.0)
    assert we == pytest.approx(WIND[0], abs=1e-9)
    assert wn + air == pytest.approx(20.0 + WIND[1], abs=1e-9)


def fix(t_s: float, yaw_rad: float, air: float = 20.0, heading: bool = True) -> VehiclePosition:
    return VehiclePosition(int(t_s * NS), "v1", 35.7, -78.7, 100.0, 40.0, vn_mps=air * math.cos(yaw_rad) + WIND[1],
                           ve_mps=air * math.sin(yaw_rad) + WIND[0],
                           heading_deg=math.degrees(yaw_rad) % 360.0 if heading else None)


def test_estimate_window_and_still_air_rules() -> None:
    w = WindEstimate(window_s=30.0)
    for i in range(MIN_FIXES - 1):
        w.add(fix(i, 0.3 * i))
    assert w.wind_en(20.0) == (0.0, 0.0)  # too few fixes: still air
    w.add(fix(MIN_FIXES - 2, 5.0))  # the same source time again (a step without a new fix): not counted twice
    w.add(fix(50.0, 1.0, heading=False))  # no heading: says nothing of the air
    assert w.wind_en(20.0) == (0.0, 0.0)
    for i in range(MIN_FIXES - 1, 40):
        w.add(fix(i, 0.3 * i))
    we, wn = w.wind_en(20.0)
    assert math.hypot(we - WIND[0], wn - WIND[1]) < 1e-6
    assert len(w._fixes) == 31  # 9..39 s: the window is 30 s behind the newest fix
    gale = WindEstimate()
    for i in range(20):
        gale.add(VehiclePosition(i * NS, "v1", 35.7, -78.7, 100.0, 40.0, vn_mps=20.0 * math.cos(0.3 * i),
                                 ve_mps=20.0 * math.sin(0.3 * i) + 30.0, heading_deg=math.degrees(0.3 * i) % 360))
    assert math.hypot(*gale.wind_en(20.0)) == pytest.approx(MAX_WIND_FRACTION * 20.0)


def test_an_implausible_velocity_is_left_out_and_counted() -> None:
    """A fix with a finite but absurd velocity (1e300 m/s east: a corrupt field) changes nothing: the wind is the one
    the other fixes give, and the fix is counted."""
    clean, poisoned = WindEstimate(), WindEstimate()
    for i in range(20):
        clean.add(fix(i, 0.3 * i))
        poisoned.add(fix(i, 0.3 * i) if i != 12 else msgspec.structs.replace(fix(i, 0.3 * i), ve_mps=1e300))
    assert poisoned.implausible == 1 and clean.implausible == 0
    assert math.hypot(*(np.subtract(poisoned.wind_en(20.0), WIND))) < 1e-6
    assert math.hypot(*(np.subtract(clean.wind_en(20.0), WIND))) < 1e-6


def test_estimate_on_the_simulators_windy_fixed_wing() -> None:
    """gtu-sim seed 27: 3 m/s from 45 degrees with 0.8 m/s gusts, its mission's loiters and turns at 20 m/s, fixes as
    the planner sees them (one per 1 s step): after the first window, the median error is under 1 m/s."""
    r = simulate("gtu-sim", 27, 300)
    truth = r.scenario.wind.steady_en()
    fx = r.fixes
    w = WindEstimate()
    errs = []
    for i in range(0, fx.t_ns.size, 5):
        w.add(VehiclePosition(int(fx.t_ns[i]), "v1", float(fx.lat[i]), float(fx.lon[i]), float(fx.alt_m[i]),
                              float(fx.rel_alt_m[i]), vn_mps=float(fx.vn[i]), ve_mps=float(fx.ve[i]),
                              vd_mps=float(fx.vd[i]), heading_deg=float(fx.heading_deg[i]) % 360.0))
        if (fx.t_ns[i] - fx.t_ns[0]) > 60 * NS:
            we, wn = w.wind_en(20.0)
            errs.append(math.hypot(we - truth[0], wn - truth[1]))
    assert len(errs) > 200
    assert float(np.median(errs)) < 1.0, np.percentile(errs, [50, 90])


def test_tracks_in_wind_keep_airspeed_and_turn_rate_in_the_air() -> None:
    """In a wind, each 1 s step is the air velocity (cruise, the nose turning no faster than v / r_min) plus the wind;
    in still air the tracks are what they were (the same function with wind (0, 0))."""
    v, r_min = 20.0, 60.0
    targets = np.array([[300.0, -300.0], [-200.0, 0.0], [0.0, 50.0]])
    still = cand.fixed_wing_paths((0.0, 0.0), 0.0, targets, cand.FixedWing(v, r_min, 80.0), 40)
    windy = cand.fixed_wing_paths((0.0, 0.0), 0.0, targets, cand.FixedWing(v, r_min, 80.0, wind_en=WIND), 40)
    assert not np.allclose(still, windy)
    air = np.diff(np.concatenate((np.zeros((3, 1, 2)), windy), axis=1), axis=1) - np.asarray(WIND)
    # a step's chord is a little shorter than its arc while turning: within 2% of cruise
    assert np.allclose(np.hypot(air[..., 0], air[..., 1]), v, rtol=0.02)
    heading = np.unwrap(np.arctan2(air[..., 0], air[..., 1]), axis=1)
    assert np.abs(np.diff(heading, axis=1)).max() <= v / r_min * 1.0 + 1e-6
    # the loiter about the target holds on the ground: after 40 s it is near its circle, not blown away
    d_end = np.hypot(*(windy[:, -1] - targets).T)
    assert (d_end < 80.0 + 3 * r_min).all(), d_end


def test_the_gate_refuses_a_turn_the_wind_carries_out_of_the_fence() -> None:
    """110 m inside the west edge, flying west at 20 m/s air speed, a waypoint behind it to the north: in still air
    its right turn (58 m radius, begun after its 1.17 s roll reversal) keeps its 10 m track margin (35 m in); a
    5 m/s tailwind carries the same turn to 5 m from the edge, and the gate says so; further in, it passes in the wind
    too."""
    fence, frame = square()  # 1000 m square about the origin
    wp = at(frame, -330.0, 150.0, 40.0, FIXED_WING.loiter_radius_m)
    here = msgspec.structs.replace(pos(frame, -390.0, 0.0), ve_mps=-20.0, heading_deg=270.0)
    assert safety.path_reason(here, (wp,), fence, 20.0, 100.0, FIXED_WING) is None
    blown = msgspec.structs.replace(here, ve_mps=-25.0)
    assert safety.path_reason(blown, (wp,), fence, 20.0, 100.0, FIXED_WING, (-5.0, 0.0)) == (
        "the turn-limited track to waypoint 1 leaves the fence in the 5.0 m/s wind")
    inner = msgspec.structs.replace(pos(frame, -350.0, 0.0), ve_mps=-25.0, heading_deg=270.0)
    assert safety.path_reason(inner, (wp,), fence, 20.0, 100.0, FIXED_WING, (-5.0, 0.0)) is None


def test_the_planner_estimates_the_wind_for_a_fixed_wing_and_says_it_in_the_plan() -> None:
    """A fixed-wing circling in WIND: from its tenth fix on, the plan carries the wind and the strategy plans in it;
    a multirotor's plan carries none."""
    world = World()
    script = Script(target=lambda t: (100.0, 100.0))
    planner = Planner(config(airframe=FIXED_WING, alt_min_m=20.0, alt_max_m=100.0, engage=False), script)
    plans = []
    for k in range(20):
        base = world.inputs(float(k))
        yaw = 0.35 * k
        assert base.position is not None
        p = msgspec.structs.replace(base.position, ve_mps=20.0 * math.sin(yaw) + WIND[0],
                                    vn_mps=20.0 * math.cos(yaw) + WIND[1], heading_deg=math.degrees(yaw) % 360.0)
        plans.append(planner.step(Inputs(base.now_ns, p, base.autopilot, base.channels, T0)).plan)
    assert plans[0].wind_e_mps == 0.0 and plans[0].wind_n_mps == 0.0  # too few fixes yet: still air
    assert plans[-1].wind_e_mps == pytest.approx(WIND[0], abs=0.01)
    assert plans[-1].wind_n_mps == pytest.approx(WIND[1], abs=0.01)
    assert script.calls[-1].wind_en == pytest.approx(WIND, abs=1e-6)
    multirotor = Planner(config(), Script())
    assert multirotor.step(world.inputs(0.0)).plan.wind_e_mps is None

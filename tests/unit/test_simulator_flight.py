"""Fixed-wing kinematics: bank-limited turns, speed bounds, circles flown true, take-off to landing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rssiloc.services.simulator import plan as P
from rssiloc.services.simulator.flight import MODE_LOITER, Airframe, G, Wind, fly


def _plan(loiter_radius: float = 150.0, survey: tuple[P.Leg, ...] = ()) -> P.Plan:
    return P.Plan(P.Takeoff(100.0, 0.0), P.Loiter(0.0, 600.0, loiter_radius, 100.0, 2.0, first=True), survey,
                  P.Land(0.0, 0.0, 0.0))


@pytest.mark.parametrize("wind", [Wind(), Wind(6.0, 270.0, 1.5)])
def test_turn_radius_never_below_bank_limit_and_speeds_in_bounds(wind: Wind) -> None:
    af = Airframe()
    # a loiter tighter than the aircraft can fly and zig-zag waypoints force saturated turns
    survey = tuple(P.random_waypoints(np.random.default_rng(3), 0.0, 600.0, 400.0, 12, 120.0, speed_mps=24.0))
    tr = fly(_plan(20.0, survey), af, wind, np.random.default_rng(0))
    air = tr.airborne
    assert air.sum() > 1000
    assert np.all(np.abs(tr.roll) <= math.radians(af.bank_max_deg) + 1e-12)
    v = tr.airspeed[air]
    assert v.min() >= af.v_min - 1e-9 and v.max() <= af.v_max + 1e-9
    rate = np.abs(tr.yaw_rate[air])
    turning = rate > 1e-6
    radius = v[turning] / rate[turning]
    r_min = v[turning] ** 2 / (G * math.tan(math.radians(af.bank_max_deg)))
    assert np.all(radius >= r_min * (1 - 1e-9))
    assert np.any(radius < 1.05 * r_min), "the test never saturated the bank limit"
    assert np.all(tr.vu[air] <= af.climb_max + 1e-9) and np.all(tr.vu[air] >= -af.sink_max - 1e-9)


def test_loiter_flies_the_commanded_circle_in_calm_air() -> None:
    tr = fly(_plan(150.0), Airframe(), Wind(), np.random.default_rng(0))
    t0, t1 = tr.first_loiter_t
    m = (tr.t > t0 + 20.0) & (tr.t < t1) & (tr.mode == MODE_LOITER)
    r = np.hypot(tr.x[m], tr.y[m] - 600.0)
    assert m.sum() > 500
    assert abs(r.mean() - 150.0) < 3.0 and r.std() < 3.0
    # two turns at ~20 m/s on a 150 m circle take 2 * 2 pi 150 / 20 = 94 s
    assert 80.0 < t1 - t0 < 110.0


def test_tight_loiter_is_flown_at_the_minimum_radius_not_below() -> None:
    af = Airframe()
    tr = fly(_plan(20.0), af, Wind(), np.random.default_rng(0))
    t0, t1 = tr.first_loiter_t
    m = (tr.t > t0 + 15.0) & (tr.t < t1)
    r_min = af.v_cruise**2 / (G * math.tan(math.radians(af.bank_max_deg)))
    r = np.hypot(tr.x[m], tr.y[m] - 600.0)
    assert m.sum() > 200
    assert r.min() >= 0.95 * r_min and r.mean() == pytest.approx(1.1 * r_min, rel=0.1)


def test_takes_off_flies_and_lands_near_home() -> None:
    survey = tuple(P.lawnmower(0.0, 800.0, 400.0, 400.0, 200.0, 100.0))
    tr = fly(_plan(150.0, survey), Airframe(), Wind(3.0, 90.0, 0.5), np.random.default_rng(1))
    assert not tr.airborne[0] and not tr.airborne[-1]
    assert tr.h.max() == pytest.approx(100.0, abs=3.0)
    assert math.hypot(tr.x[-1], tr.y[-1]) < 250.0  # touchdown at home, then the roll-out
    assert tr.h[-1] == 0.0 and math.hypot(tr.ve[-1], tr.vn[-1]) < 0.5
    assert tr.leg[-1] == len(tr.legs) - 1


def test_ground_velocity_is_air_velocity_plus_steady_wind() -> None:
    wind = Wind(5.0, 270.0, 0.0)  # from the west: blows toward +x
    tr = fly(_plan(150.0), Airframe(), wind, np.random.default_rng(0))
    air = tr.airborne
    we = tr.ve[air] - tr.airspeed[air] * np.sin(tr.yaw[air])
    wn = tr.vn[air] - tr.airspeed[air] * np.cos(tr.yaw[air])
    assert np.allclose(we, 5.0, atol=1e-9) and np.allclose(wn, 0.0, atol=1e-9)


def test_duration_repeats_the_survey_and_cuts_the_flight() -> None:
    survey = tuple(P.lawnmower(0.0, 800.0, 300.0, 300.0, 150.0, 100.0))
    once = fly(_plan(150.0, survey), Airframe(), Wind(), np.random.default_rng(0))
    long = fly(_plan(150.0, survey), Airframe(), Wind(), np.random.default_rng(0), duration_s=2000.0)
    short = fly(_plan(150.0, survey), Airframe(), Wind(), np.random.default_rng(0), duration_s=60.0)
    assert len(long.legs) > len(once.legs) and long.t[-1] <= 2000.0 + 1e-9 and long.t[-1] > once.t[-1]
    assert short.t[-1] == pytest.approx(60.0) and short.airborne[-1]


def test_flight_is_deterministic_for_a_seed() -> None:
    a = fly(_plan(), Airframe(), Wind(4.0, 0.0, 1.0), np.random.default_rng(7))
    b = fly(_plan(), Airframe(), Wind(4.0, 0.0, 1.0), np.random.default_rng(7))
    c = fly(_plan(), Airframe(), Wind(4.0, 0.0, 1.0), np.random.default_rng(8))
    assert np.array_equal(a.x, b.x) and not np.array_equal(a.x[: c.x.size], c.x[: a.x.size])

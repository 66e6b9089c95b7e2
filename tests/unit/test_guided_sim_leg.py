"""The simulator's guided leg and modes (issue 15 item 5): a LiveFlight in GUIDED flies to the commanded point (a
multirotor hovers there, a fixed-wing circles it at the loiter radius), within the airframe's speed and altitude
limits; commands are refused outside GUIDED, and a switch out of GUIDED stops following them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rssiloc.schemas.messages import GuidanceCommand
from rssiloc.services.simulator import modes
from rssiloc.services.simulator.guidance import DEFAULT_LOITER_RADIUS_M, MODE_AUTO, MODE_GUIDED, MODE_LOITER
from rssiloc.services.simulator.live import LiveFlight


def goto(lf: LiveFlight, x: float, y: float, alt: float, radius: float = 0.0, speed: float | None = None
         ) -> tuple[bool, str]:
    lat, lon = lf.frame.to_geodetic([x], [y])
    return lf.command(GuidanceCommand(t_ns=lf.t_ns, vehicle="v1", seq=1, lat=float(lat[0]), lon=float(lon[0]),
                                      rel_alt_m=alt, loiter_radius_m=radius, speed_mps=speed))


def run(lf: LiveFlight, seconds: float) -> np.ndarray:
    """Fly `seconds`; (N, 5) true x, y, h, ground speed, mode of every step."""
    rows = []
    for _ in range(round(seconds / lf.dt_s)):
        lf.step()
        r = lf.last_record
        assert r is not None
        rows.append((r.x, r.y, r.h, math.hypot(r.ve, r.vn), r.mode))
    return np.array(rows)


def guided_at(airframe: str, after_s: float = 60.0, seed: int = 1) -> LiveFlight:
    lf = LiveFlight("afar", seed, airframe=airframe, guided_after_s=after_s)
    run(lf, after_s + 0.5)
    assert lf.mode == MODE_GUIDED
    return lf


@pytest.mark.timeout(60)
def test_multirotor_flies_to_the_point_and_hovers_there() -> None:
    lf = guided_at("multirotor")
    ok, why = goto(lf, 100.0, 200.0, 50.0, speed=8.0)
    assert ok, why
    track = run(lf, 90.0)
    d = np.hypot(track[:, 0] - 100.0, track[:, 1] - 200.0)
    arrived = int(np.argmax(d < 2.0))
    assert d[arrived] < 2.0 and arrived * lf.dt_s < 60.0  # ~230 m at 8 m/s, with braking
    hold = track[arrived + 50:]  # 5 s after arriving: a hover, not a circle
    assert np.max(np.hypot(hold[:, 0] - 100.0, hold[:, 1] - 200.0)) < 2.0
    assert np.max(hold[:, 3]) < 0.5 and np.all(np.abs(hold[:, 2] - 50.0) < 1.0)
    assert np.max(track[50:, 3]) < 8.0 + 0.3  # the commanded speed once it has slowed from cruise (10 m/s)
    assert set(track[:, 4].astype(int)) == {MODE_GUIDED}
    beats = [o.autopilot for o in (lf.step() for _ in range(10)) if o.autopilot is not None]
    assert lf.custom_mode == 4 and [(b.custom_mode, b.mode, b.guided) for b in beats] == [(4, "GUIDED", True)]


@pytest.mark.timeout(60)
def test_fixed_wing_loiters_about_the_point_at_the_loiter_radius() -> None:
    lf = guided_at("fixed-wing")
    ok, _ = goto(lf, 0.0, 600.0, 80.0, radius=90.0)
    assert ok and lf.custom_mode == 15  # ArduPlane's GUIDED
    track = run(lf, 240.0)
    r = np.hypot(track[:, 0], track[:, 1] - 600.0)
    circling = track[-900:]  # the last 90 s: well after reaching the circle
    rc = np.hypot(circling[:, 0], circling[:, 1] - 600.0)
    assert abs(np.median(rc) - 90.0) < 10.0 and np.ptp(rc) < 40.0  # wind (4 m/s) and gusts wobble it a little
    assert np.min(r) < 110.0
    assert np.all(np.abs(circling[:, 2] - 80.0) < 3.0)
    # swept angle: it goes round, it does not stand off
    ang = np.unwrap(np.arctan2(circling[:, 1] - 600.0, circling[:, 0]))
    assert abs(ang[-1] - ang[0]) > 2 * math.pi


@pytest.mark.timeout(60)
def test_fixed_wing_without_a_radius_circles_at_its_default() -> None:
    lf = guided_at("fixed-wing")
    x, y, _ = lf.position_xy()
    track = run(lf, 120.0)  # GUIDED with no command: circle where the switch happened, as ArduPlane does
    rc = np.hypot(track[-600:, 0] - x, track[-600:, 1] - y)
    # at 20 m/s and 35 deg of bank the tightest circle is ~64 m, and a 4 m/s wind widens it: ArduPlane's L1 loiter
    # flies a circle that tight wide as well
    assert DEFAULT_LOITER_RADIUS_M - 5.0 < np.median(rc) < 1.5 * DEFAULT_LOITER_RADIUS_M


@pytest.mark.timeout(60)
# above WPNAV_SPEED (v_cruise, 10 m/s) a GUIDED go-to is not faster: ArduCopter SITL, asked 12 m/s, flew 10.0 at p90
@pytest.mark.parametrize(("alt", "speed", "want_alt", "max_speed"),
                         [(300.0, 50.0, 100.0, 10.0), (40.0, 12.0, 40.0, 10.0), (2.0, 0.2, 20.0, 1.0)])
def test_multirotor_clamps_speed_and_altitude_into_its_limits(alt: float, speed: float, want_alt: float,
                                                             max_speed: float) -> None:
    lf = guided_at("multirotor")
    x, y, _ = lf.position_xy()
    ok, _ = goto(lf, x + 400.0, y, alt, speed=speed)
    assert ok
    track = run(lf, 70.0)
    assert np.all(track[:, 2] <= 100.0 + 0.5) and np.all(track[-100:, 2] >= 20.0 - 0.5)
    assert abs(track[-1, 2] - want_alt) < 1.0
    assert np.max(track[80:, 3]) <= max_speed + 0.3  # once it has left the speed it flew at before
    assert np.max(track[80:, 3]) > 0.8 * max_speed  # it does fly at the limit


@pytest.mark.timeout(60)
def test_fixed_wing_speed_stays_within_its_airspeed_limits() -> None:
    lf = guided_at("fixed-wing")
    for speed in (3.0, 60.0):
        goto(lf, 300.0, 300.0, 80.0, speed=speed)
        run(lf, 40.0)
        air = lf.trajectory().airspeed[-300:]
        assert np.all(air >= 15.0 - 1e-9) and np.all(air <= 25.0 + 1e-9)


@pytest.mark.timeout(60)
def test_commands_are_refused_outside_guided() -> None:
    lf = LiveFlight("afar", 2)
    run(lf, 30.0)
    assert lf.mode != MODE_GUIDED
    ok, why = goto(lf, 0.0, 100.0, 40.0)
    assert not ok and "GUIDED" in why


@pytest.mark.timeout(60)
@pytest.mark.parametrize("airframe", ["multirotor", "fixed-wing"])
def test_a_switch_out_of_guided_stops_following_commands(airframe: str) -> None:
    lf = guided_at(airframe)
    target = (130.0, 230.0)
    assert goto(lf, *target, 50.0)[0]
    run(lf, 5.0)
    assert lf.set_mode(modes.reported(MODE_AUTO, lf.airframe))  # the pilot takes the aircraft back into AUTO
    assert lf.mode != MODE_GUIDED
    assert not goto(lf, *target, 50.0)[0]  # refused from now on
    track = run(lf, 60.0)
    # it flies the plan again (the lawnmower), not to the target: it does not settle there
    d = np.hypot(track[:, 0] - target[0], track[:, 1] - target[1])
    assert np.min(d[-100:]) > 20.0
    assert MODE_GUIDED not in set(track[:, 4].astype(int))


@pytest.mark.timeout(60)
def test_loiter_holds_where_the_switch_happened_and_unknown_modes_are_refused() -> None:
    lf = guided_at("multirotor")
    assert not lf.set_mode(9)  # ArduCopter LAND: not a mode this simulator flies
    assert lf.mode == MODE_GUIDED
    assert lf.set_mode(5)  # ArduCopter LOITER
    x, y, _ = lf.position_xy()
    track = run(lf, 30.0)
    assert lf.mode == MODE_LOITER and lf.custom_mode == 5
    assert np.max(np.hypot(track[-100:, 0] - x, track[-100:, 1] - y)) < 8.0  # braked to a stop near it


@pytest.mark.timeout(60)
def test_rtl_brings_a_multirotor_home_and_the_flight_ends_landed() -> None:
    lf = guided_at("multirotor")
    assert lf.set_mode(6)  # ArduCopter RTL
    while not lf.done:
        lf.step()
    r = lf.last_record
    assert r is not None and math.hypot(r.x, r.y) < 3.0 and r.h < 0.5 and not r.airborne
    assert (lf.t_ns - lf.t0_ns) / 1e9 < 600.0  # it landed before the budget ran out


@pytest.mark.timeout(60)
def test_the_simulated_pilot_takes_it_back_into_loiter_at_guided_until() -> None:
    lf = LiveFlight("afar", 1, guided_after_s=40.0, guided_until_s=70.0, duration_s=120.0)
    modes_seen = []
    while not lf.done:
        o = lf.step()
        if o.autopilot is not None:
            modes_seen.append(((o.t_ns - lf.t0_ns) // 10**9, o.autopilot.mode))
        t = lf.last_record.t if lf.last_record is not None else 0.0
        if abs(t - 50.0) < 1e-6:
            assert goto(lf, 100.0, 100.0, 45.0)[0]
        if abs(t - 80.0) < 1e-6:
            assert not goto(lf, 100.0, 100.0, 45.0)[0]  # in LOITER: refused
    assert dict(modes_seen)[39] == "AUTO" and dict(modes_seen)[40] == "GUIDED" and dict(modes_seen)[69] == "GUIDED"
    assert {m for t, m in modes_seen if t >= 70} == {"LOITER"}
    assert lf.commands_accepted == 1 and lf.commands_rejected == 1

"""LiveFlight is the batch simulator stepped (issue 15 item 5): left alone it outputs exactly `simulate()`'s samples
and fixes; it is deterministic for a seed, commands included; the afar scenarios have the challenge's geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rssiloc.schemas.messages import GuidanceCommand
from rssiloc.services.runtime.geo.frame import LocalFrame
from rssiloc.services.simulator import mavlink_out
from rssiloc.services.simulator.api import simulate
from rssiloc.services.simulator.live import LiveFlight, StepOutput, positions_of, samples_of
from rssiloc.services.simulator.plan import Hover, Waypoint
from rssiloc.services.simulator.scenarios import (
    AFAR_FLIGHT_BOX,
    AFAR_ROVER_BOX,
    build,
    fence_geojson,
    fence_of,
    fence_xy,
)


def fly_all(lf: LiveFlight, command_at_s: float | None = None) -> list[StepOutput]:
    outs = []
    while not lf.done:
        o = lf.step()
        outs.append(o)
        if command_at_s is not None and abs((o.t_ns - lf.t0_ns) / 1e9 - command_at_s) < 1e-6:
            lat, lon = lf.frame.to_geodetic([80.0], [150.0])
            assert lf.command(GuidanceCommand(t_ns=o.t_ns, vehicle="v1", seq=1, lat=float(lat[0]),
                                              lon=float(lon[0]), rel_alt_m=45.0))[0]
    return outs


@pytest.mark.timeout(60)
@pytest.mark.parametrize(("scenario", "seed", "duration"), [("afar", 1, None), ("afar-hover", 5, None),
                                                            ("konya", 4, 400.0)])
def test_left_alone_it_outputs_the_batch_paths_very_samples_and_fixes(scenario: str, seed: int,
                                                                      duration: float | None) -> None:
    outs = fly_all(LiveFlight(scenario, seed, duration_s=duration))
    batch = simulate(scenario, seed, duration)
    assert [s for o in outs for s in o.samples] == samples_of(batch)
    assert [o.position for o in outs if o.position is not None] == positions_of(batch)
    beats = [o.autopilot for o in outs if o.autopilot is not None]
    assert len(beats) == round(batch.trajectory.t[-1]) + 1  # 1 Hz, from the first step
    kind = batch.scenario.airframe_kind
    assert {b.vehicle_type for b in beats} == {2 if kind == "multirotor" else 1}


@pytest.mark.timeout(60)
def test_same_seed_same_outputs_commands_included() -> None:
    a = fly_all(LiveFlight("afar", 7, guided_after_s=90.0, duration_s=200.0), command_at_s=100.0)
    b = fly_all(LiveFlight("afar", 7, guided_after_s=90.0, duration_s=200.0), command_at_s=100.0)
    assert a == b
    c = fly_all(LiveFlight("afar", 8, guided_after_s=90.0, duration_s=200.0), command_at_s=100.0)
    assert [s.rssi_dbm for o in a for s in o.samples] != [s.rssi_dbm for o in c for s in o.samples]
    # the guided flight went elsewhere than the plan, with the same measurement models
    alone = fly_all(LiveFlight("afar", 7, duration_s=200.0))
    assert [o.position for o in a[:900]] == [o.position for o in alone[:900]]  # identical until the switch
    assert a[1900].position != alone[1900].position
    assert any(o.autopilot is not None and o.autopilot.guided for o in a)


@pytest.mark.timeout(60)
def test_afar_puts_the_rover_anywhere_in_its_box_partly_outside_the_flight_box() -> None:
    rx0, ry0, rx1, ry1 = AFAR_ROVER_BOX
    fx0, fy0, fx1, fy1 = AFAR_FLIGHT_BOX
    assert (rx1 - rx0, ry1 - ry0) == (280.0, 285.0) and (fx1 - fx0, fy1 - fy0) == (300.0, 270.0)
    pts = []
    for seed in range(300):
        sc = build("afar", seed)
        (rover,) = sc.targets
        assert rx0 <= rover.x <= rx1 and ry0 <= rover.y <= ry1
        assert sc.beacon.channel == 7 and rover.channel == 0
        pts.append((rover.x, rover.y))
    p = np.array(pts)
    outside = (p[:, 0] > fx1) | (p[:, 1] > fy1) | (p[:, 0] < fx0) | (p[:, 1] < fy0)
    assert 0.05 < outside.mean() < 0.4  # (280 x 285 - 250 x 260) / (280 x 285) = 19 % of the box is outside
    # uniform: each quarter of the box gets about a quarter of the seeds
    qx, qy = p[:, 0] > (rx0 + rx1) / 2, p[:, 1] > (ry0 + ry1) / 2
    for quarter in (qx & qy, qx & ~qy, ~qx & qy, ~qx & ~qy):
        assert 0.15 < quarter.mean() < 0.35


@pytest.mark.timeout(60)
def test_afar_fence_is_the_flight_box_as_a_closed_ccw_lon_lat_ring_with_home_and_the_plan_inside() -> None:
    ring = fence_of("afar")
    assert len(ring) == 5 and ring[0] == ring[-1]
    sc = build("afar", 0)
    frame = LocalFrame(sc.home[0], sc.home[1])
    x, y = frame.to_local([p[1] for p in ring], [p[0] for p in ring])
    assert np.allclose(np.column_stack([x, y])[:4], fence_xy(sc), atol=1e-3)
    area2 = sum(x[i] * y[i + 1] - x[i + 1] * y[i] for i in range(4))
    assert area2 > 0  # counter-clockwise, as RFC 7946 wants an exterior ring
    assert abs(area2 / 2 - 300 * 270) < 1.0
    fx0, fy0, fx1, fy1 = AFAR_FLIGHT_BOX
    assert fx0 < 0 < fx1 and fy0 < 0 < fy1  # home (0, 0) is inside
    for leg in sc.plan.survey:
        assert isinstance(leg, Waypoint) and fx0 < leg.x < fx1 and fy0 < leg.y < fy1
    doc = fence_geojson("afar")
    assert doc["type"] == "Feature" and doc["geometry"]["type"] == "Polygon"  # type: ignore[index]
    # the default plan flown stays inside the box (a lawnmower 15 m inside its edges)
    for seed in (0, 1):
        tr = simulate("afar", seed).trajectory
        assert np.all((tr.x > fx0) & (tr.x < fx1) & (tr.y > fy0) & (tr.y < fy1))
    # a fixed-wing scenario's fence holds its whole plan
    gx = fence_xy(build("gtu-sim", 0))
    tr = simulate("gtu-sim", 0, 600.0).trajectory
    assert gx[0][0] < tr.x.min() and tr.x.max() < gx[1][0] and gx[0][1] < tr.y.min() and tr.y.max() < gx[2][1]


@pytest.mark.timeout(60)
def test_afar_is_a_ten_minute_multirotor_flight_at_40_m_and_afar_hover_hovers_at_the_lawnmowers_end() -> None:
    for name in ("afar", "afar-hover"):
        sim = simulate(name, 3)
        tr = sim.trajectory
        assert tr.t[-1] == pytest.approx(600.0) and sim.scans.t_ns.size == 600
        up = tr.t > 30.0
        assert np.all(np.abs(tr.h[up] - 40.0) < 1.5)
        speed = np.hypot(tr.ve, tr.vn)
        assert speed.max() <= 10.0 + 1e-6  # its cruise speed; the airframe's limit is 20
        assert sim.truth["airframe"]["kind"] == "multirotor"
    hover = simulate("afar-hover", 3).trajectory
    last = hover.legs[-1]
    at = hover.t > 400.0  # the lawnmower ends at ~370 s: then a hover for the rest of the 10 minutes
    assert isinstance(last, Hover)
    assert np.max(np.hypot(hover.x[at] - last.x, hover.y[at] - last.y)) < 2.0
    assert np.max(np.hypot(hover.ve, hover.vn)[at]) < 0.3
    # turn in place: the multirotor brakes into each lawnmower corner and leaves it on the new line; no turn circle
    for leg in hover.legs[3:-1]:
        assert isinstance(leg, Waypoint)
        d = np.hypot(hover.x - leg.x, hover.y - leg.y)
        assert d.min() < 2.0
        assert np.min(np.hypot(hover.ve, hover.vn)[d < 2.5]) < 5.0  # half its cruise speed at most


@pytest.mark.timeout(60)
def test_batch_heartbeat_of_a_multirotor_is_arducopters() -> None:
    sim = simulate("afar", 0, 30.0)
    enc = mavlink_out.Encoders()
    parser = enc.autopilot.__class__(None, 255, 0)
    beats = []
    for _t, buf in mavlink_out.frames(sim, enc):
        for m in parser.parse_buffer(buf) or []:
            if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                beats.append(m)
    assert {(b.type, b.autopilot) for b in beats} == {(2, 3)}
    # ArduCopter AUTO: its take-off and calibration circle are mission items; never a Plane number
    assert {b.custom_mode for b in beats} == {3}
    assert all(b.base_mode & 1 and b.base_mode & 128 for b in beats)
    assert math.isclose(len(beats), 31)


def test_afar_twin_is_afar_in_the_measured_environment() -> None:
    """afar-twin: the same rover, box, plan and airframe as afar per seed; the radio environment measured from the
    four AERPAW AFAR runs (bench/bench_afar_environment.py): n ~2, 1.5 dB shadowing, no NLOS patches."""
    for seed in (0, 4):
        campus, twin = build("afar", seed), build("afar-twin", seed)
        (tc,), (tt,) = campus.targets, twin.targets
        assert (tt.x, tt.y) == (tc.x, tc.y) and twin.plan == campus.plan and twin.fence == campus.fence
        assert twin.airframe_kind == "multirotor" and twin.time_budget_s == campus.time_budget_s
        assert tt.nlos_patches == () and tc.nlos_patches
        assert (tt.sigma_db, tt.shadowing_corr_m) == (1.5, 20.0) and abs(tt.n - 2.0) < 0.7
    assert fence_of("afar-twin") == fence_of("afar")

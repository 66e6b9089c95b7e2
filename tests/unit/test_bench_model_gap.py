"""bench/model_gap.py: a flight's accepted go-tos replayed into our simulator's aircraft. Fed a flight that our own
simulator flew (in calm air, as the replay flies), the two tracks must agree; a go-to left out must show."""

from __future__ import annotations

import dataclasses

import msgspec
import pytest

from bench.model_gap import model_gap
from rssiloc.schemas.messages import GuidanceAck, GuidanceCommand
from rssiloc.services.simulator import modes as M
from rssiloc.services.simulator.guidance import MODE_GUIDED
from rssiloc.services.simulator.live import LiveFlight
from rssiloc.services.simulator.scenarios import build
from tests.support.sitl_flight import NS, SitlFlight

pytestmark = pytest.mark.timeout(120)
TARGETS = [(-100.0, 60.0), (80.0, 200.0), (120.0, 20.0), (-60.0, 180.0)]  # local m, inside afar's box


def flown_by_our_simulator(seed: int = 1) -> SitlFlight:
    """afar in calm air: GUIDED once 1 m below the search altitude (as SITL's pilot hands over), a go-to every 30 s
    from 25 s, a scan's position every second."""
    sc = build("afar", seed)
    sc = dataclasses.replace(sc, wind=dataclasses.replace(sc.wind, speed=0.0, gust_std=0.0))
    fl = LiveFlight(sc, seed, airframe="multirotor", duration_s=200.0)
    f = SitlFlight("info", seed, None, "afar")
    t0, next_scan, k = fl.t_ns, fl.t_ns, 0
    while not fl.done and fl.t_ns - t0 < 160 * NS:
        out = fl.step()
        x, y, h = fl.position_xy()
        if fl.mode != MODE_GUIDED and h >= 39.0:  # up: the pilot hands over, as SITL's does
            fl.set_mode(M.reported(MODE_GUIDED, "multirotor"))
        if out.t_ns >= next_scan:
            lat, lon = fl.frame.to_geodetic([x], [y])
            f.track.append((out.t_ns, float(lat[0]), float(lon[0]), h))
            next_scan += NS
        if k < len(TARGETS) and out.t_ns - t0 >= (25 + 30 * k) * NS:
            lat, lon = fl.frame.to_geodetic([TARGETS[k][0]], [TARGETS[k][1]])
            cmd = GuidanceCommand(t_ns=out.t_ns, vehicle="v1", seq=k + 1, lat=float(lat[0]), lon=float(lon[0]),
                                  rel_alt_m=40.0, speed_mps=8.0)
            assert fl.command(cmd)[0]
            f.commands.append(cmd)
            f.acks.append(GuidanceAck(t_ns=out.t_ns, vehicle="v1", seq=k + 1, result="accepted",
                                      command="mission-item"))
            k += 1
    f.liftoff_ns = next(t for t, _la, _lo, h in f.track if h >= 1.0)
    f.airborne_ns = next(t for t, _la, _lo, h in f.track if h >= 36.0)
    return f


def test_our_own_flight_replayed_is_the_same_track() -> None:
    f = flown_by_our_simulator()
    gap = model_gap(f, 120.0)
    assert gap is not None and gap.replayed == len(TARGETS) and gap.rejected == 0
    assert gap.gap_p90_m < 3.0  # the scan clock against lift-off: a second at most between them
    assert gap.model_path_m == pytest.approx(gap.sitl_path_m, rel=0.03)


def test_a_go_to_the_replay_never_saw_shows_as_a_gap() -> None:
    f = flown_by_our_simulator()
    f.acks = [msgspec.structs.replace(a, result="rejected") if a.seq == 2 else a for a in f.acks]
    gap = model_gap(f, 120.0)
    assert gap is not None and gap.replayed == len(TARGETS) - 1
    assert gap.gap_p90_m > 50.0  # the replay held on to the first point while the flight went to the second


def test_a_flight_without_accepted_go_tos_has_no_gap() -> None:
    f = flown_by_our_simulator()
    f.acks = []
    assert model_gap(f, 120.0) is None

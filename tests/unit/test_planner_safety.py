"""The planner's safety gate (safety.py): GUIDED only, fresh data only, fence and altitude band on every waypoint, leg
and loiter circle, and the command interval, all in source time."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rssiloc.schemas.messages import AutopilotState, VehiclePosition, Waypoint
from rssiloc.services.planner import candidates as cand
from rssiloc.services.planner import safety
from rssiloc.services.runtime.airframes import FIXED_WING, MULTIROTOR
from rssiloc.services.runtime.geo.fence import Fence, parse_fence
from rssiloc.services.runtime.geo.frame import LocalFrame

NS = 1_000_000_000
T0 = 1_700_000_000 * NS
LAT0, LON0 = -33.9, 151.2


def square(half: float = 500.0, hole: float = 0.0) -> tuple[Fence, LocalFrame]:
    frame = LocalFrame(LAT0, LON0)

    def ring(h: float) -> list[list[float]]:
        lat, lon = frame.to_geodetic([-h, h, h, -h, -h], [-h, -h, h, h, -h])
        return [[float(o), float(a)] for a, o in zip(lat, lon, strict=True)]

    rings = [ring(half)] + ([ring(hole)] if hole else [])
    return parse_fence({"type": "Polygon", "coordinates": rings}), frame


def at(frame: LocalFrame, x: float, y: float, alt: float = 40.0, radius: float = 0.0) -> Waypoint:
    lat, lon = frame.to_geodetic([x], [y])
    return Waypoint(float(lat[0]), float(lon[0]), alt, radius)


def pos(frame: LocalFrame, x: float, y: float, t_ns: int = T0) -> VehiclePosition:
    wp = at(frame, x, y)
    return VehiclePosition(t_ns, "v1", wp.lat, wp.lon, 100.0, 40.0)


def heartbeat(t_ns: int, guided: bool = True) -> AutopilotState:
    return AutopilotState(t_ns, "v1", 3, 2, 217, 4 if guided else 5, "GUIDED" if guided else "LOITER", guided, True)


def test_guided_only_and_fresh_heartbeat() -> None:
    assert safety.guided_reason(T0, None) == "no autopilot heartbeat yet"
    assert safety.guided_reason(T0, heartbeat(T0)) is None
    assert safety.guided_reason(T0 + 3 * NS, heartbeat(T0)) is None
    assert "old" in (safety.guided_reason(T0 + 3 * NS + 1, heartbeat(T0)) or "")
    assert "LOITER" in (safety.guided_reason(T0, heartbeat(T0, guided=False)) or "")


def test_stale_positions_and_estimates() -> None:
    _, frame = square()
    p = pos(frame, 0, 0)
    assert safety.stale_reason(T0, None, None, None) == "no position yet"
    assert safety.stale_reason(T0 + 3 * NS, p, None, None) is None
    assert "position 3.0 s old" in (safety.stale_reason(T0 + 3 * NS + NS // 100, p, None, None) or "")
    later = pos(frame, 0, 0, T0 + 100 * NS)
    assert safety.stale_reason(T0 + 100 * NS, later, T0 + 40 * NS, None) is None  # 60 s: still fresh
    assert "estimate 61 s old" in (safety.stale_reason(T0 + 100 * NS, later, T0 + 39 * NS, None) or "")
    # before any estimate the first sample starts the clock: an estimator that never publishes is stale too
    assert safety.stale_reason(T0 + 100 * NS, later, None, T0 + 50 * NS) is None
    assert "no estimate since the first sample" in (safety.stale_reason(T0 + 100 * NS, later, None, T0) or "")


def test_path_inside_fence_band_and_circles() -> None:
    fence, frame = square(500.0, hole=100.0)
    here = pos(frame, -300, -300)
    ok = [at(frame, 300, -300), at(frame, 300, 300)]
    assert safety.path_reason(here, ok, fence, 30, 50, MULTIROTOR) is None
    assert safety.path_reason(here, [], fence, 30, 50, MULTIROTOR) == "no waypoint"
    assert "altitude band" in (safety.path_reason(here, [at(frame, 0, -300, alt=51)], fence, 30, 50, MULTIROTOR) or "")
    assert "waypoint 2 outside" in (safety.path_reason(here, [ok[0], at(frame, 600, 0)], fence, 30, 50, MULTIROTOR)
                                    or "")
    # within the multirotor's 5 m margin of the edge
    assert "outside" in (safety.path_reason(here, [at(frame, 497, 0)], fence, 30, 50, MULTIROTOR) or "")
    # through the hole: both ends inside, the leg is not
    assert "path to waypoint 1" in (safety.path_reason(here, [at(frame, 300, 300)], fence, 30, 50, MULTIROTOR) or "")
    assert "from waypoint 1 to 2" in (safety.path_reason(here, [ok[0], at(frame, -300, 300), at(frame, 300, -250)],
                                                         fence, 30, 50, MULTIROTOR) or "")
    outside = pos(frame, 700, 0)
    assert "aircraft is outside" in (safety.path_reason(outside, ok, fence, 30, 50, MULTIROTOR) or "")


def test_loiter_circles_fixed_wing() -> None:
    fence, frame = square(500.0)
    here = pos(frame, 0, 0)
    # the default 60 m loiter + 20 m margin needs 80 m of room: 420 m out is the limit (the track flown there, a
    # 61.2 m orbit, keeps its 10 m track margin)
    assert safety.path_reason(here, [at(frame, 419, 0)], fence, 30, 50, FIXED_WING) is None
    assert "loiter circle" in (safety.path_reason(here, [at(frame, 421, 0)], fence, 30, 50, FIXED_WING) or "")
    assert safety.path_reason(here, [at(frame, 421, 0)], fence, 30, 50, MULTIROTOR) is None  # hovers
    assert "tighter" in (safety.path_reason(here, [at(frame, 0, 0, radius=30)], fence, 30, 50, FIXED_WING) or "")
    big = at(frame, 0, 0, radius=490)
    assert "loiter circle" in (safety.path_reason(here, [big], fence, 30, 50, FIXED_WING) or "")
    assert safety.path_reason(here, [big], fence, 30, 50, MULTIROTOR) is None  # 490 + its 5 m margin fit in 500
    assert "loiter circle" in (safety.path_reason(here, [at(frame, 0, 0, radius=496)], fence, 30, 50, MULTIROTOR)
                               or "")


def test_tracks_keep_the_margin_or_come_no_nearer_than_the_aircraft_is() -> None:
    """A predicted track must stay margin_m from every edge; from an aircraft already nearer than that, it may go on
    no nearer than the aircraft is (a plane flying along the edge is not trapped), and never nearer."""
    fence, _ = square()  # edges at +-500 m (within centimetres: the ring is drawn in degrees)
    distances = fence.edge_distance_xy([[0.0, 0.0], [490.0, 0.0], [510.0, 30.0]])
    assert distances == pytest.approx([500.0, 10.0, 10.0], abs=0.05)
    north = np.stack([np.zeros(20), np.linspace(10.0, 200.0, 20)], axis=1)[None]  # (1, 20, 2): 10 m steps north

    def inside(x0: float, dx: float = 0.0, margin: float = 20.0) -> bool:
        track = north + np.array([x0 + dx * np.linspace(0.0, 1.0, 20), np.zeros(20)]).T
        return bool(safety.tracks_inside(fence, np.array([x0, 0.0]), track, margin)[0])

    assert inside(400.0) and inside(400.0, dx=79.0) and not inside(400.0, dx=81.0)  # 20 m in at most
    assert inside(495.0) and inside(495.0, dx=0.9) and not inside(495.0, dx=1.1)  # along the edge 5 m in: no nearer
    assert inside(400.0, dx=81.0, margin=0.0)  # margin 0: the fence itself


def test_a_target_behind_is_checked_turning_either_way() -> None:
    """A plane flying north 100 m inside the east edge, commanded to a point behind it: the model turns the short way
    (left, away from the edge) and stays inside, but the autopilot may turn right (the L1 pursuit of a point on the
    clockwise loiter circle does, ArduPlane's capture of the centre does not), and its 58 m turn goes 16 m past the
    edge: refused. A point ahead has one way to turn and passes; so does the point behind with room both ways."""
    fence, frame = square()
    p = pos(frame, 400, 0)
    north = VehiclePosition(p.t_ns, "v1", p.lat, p.lon, 100.0, 40.0, vn_mps=20.0, heading_deg=0.0)
    here, behind = np.array([400.0, 0.0]), np.array([300.0, -300.0])
    short_way = safety.turn_track_xy(here, 0.0, behind, FIXED_WING)
    assert short_way[0, :, 0].max() < 401.0  # the model's own track turns left
    assert bool(safety.tracks_inside(fence, here, short_way, safety.track_margin_m(FIXED_WING))[0])
    assert "turn-limited track" in (safety.path_reason(north, [at(frame, 300, -300)], fence, 30, 50, FIXED_WING)
                                    or "")
    assert safety.path_reason(north, [at(frame, 300, 300)], fence, 30, 50, FIXED_WING) is None
    mid = pos(frame, 0, 0)
    middle = VehiclePosition(mid.t_ns, "v1", mid.lat, mid.lon, 100.0, 40.0, vn_mps=20.0, heading_deg=0.0)
    assert safety.path_reason(middle, [at(frame, -100, -300)], fence, 30, 50, FIXED_WING) is None  # room both ways


def test_interval() -> None:
    assert safety.interval_reason(T0, None, 2.0) is None
    assert safety.interval_reason(T0 + 2 * NS - 1, T0, 2.0) is not None
    assert safety.interval_reason(T0 + 2 * NS, T0, 2.0) is None


def test_a_fast_multirotor_turns_only_where_its_swing_stays_inside() -> None:
    """A multirotor at speed swings out to its stopping point (v * response_s + v^2 / (2 brake)) before it follows a
    new target: a turn whose swing leaves the fence is refused, the same turn slower or farther in is not; a
    fixed-wing (no brake) is checked along its turn-limited track instead."""
    fence, frame = square()
    v = 12.0
    ahead = v * MULTIROTOR.response_s + v**2 / (2.0 * MULTIROTOR.brake_mps2)  # 48 m at 12 m/s
    stop = safety.stopping_point_xy((0.0, 460.0), (0.0, v), MULTIROTOR)
    assert stop == pytest.approx((0.0, 460.0 + ahead))
    assert safety.stopping_point_xy((3.0, 4.0), (0.0, 0.0), MULTIROTOR) == pytest.approx((3.0, 4.0))
    assert safety.stopping_point_xy((3.0, 4.0), (0.0, v), FIXED_WING) == pytest.approx((3.0, 4.0))
    west = (at(frame, -200, 460),)  # a turn west, 40 m inside the north edge

    def moving(y: float, vn: float) -> VehiclePosition:
        p = pos(frame, 0, y)
        return VehiclePosition(p.t_ns, "v1", p.lat, p.lon, 100.0, 40.0, vn_mps=vn)

    why = safety.path_reason(moving(460, v), west, fence, 30, 50, MULTIROTOR)
    assert why is not None and "stopping point" in why  # 460 + 48 > 500
    assert safety.path_reason(moving(460, 4.0), west, fence, 30, 50, MULTIROTOR) is None  # 8 m: inside
    assert safety.path_reason(moving(400, v), (at(frame, -200, 400),), fence, 30, 50, MULTIROTOR) is None
    assert safety.path_reason(moving(460, v), (at(frame, 0, 480),), fence, 30, 50, MULTIROTOR) is not None
    inner = (at(frame, -200, 380),)  # its loiter circle inside the margin
    assert safety.path_reason(moving(460, v), inner, fence, 30, 50, MULTIROTOR) is not None
    # a fixed-wing has no stopping point but a turn radius (58 m at cruise): heading north 40 m from the edge it
    # cannot turn back inside; heading west there, it can
    why = safety.path_reason(moving(460, v), inner, fence, 30, 50, FIXED_WING)
    assert why is not None and "turn-limited track" in why
    p = pos(frame, 0, 460)
    west_bound = VehiclePosition(p.t_ns, "v1", p.lat, p.lon, 100.0, 40.0, ve_mps=-20.0)
    assert safety.path_reason(west_bound, inner, fence, 30, 50, FIXED_WING) is None


def test_a_reversal_onto_a_near_loiter_circle_is_refused() -> None:
    """A plane flying west 55 m from a point whose clockwise loiter circle it would fly against: an L1 pursuit of a
    point on that circle passes behind it mid-turn and flips the bank (an S-turn neither predicted turn covers), so
    the gate refuses it even in the middle of the fence; the same point flown the circle's way, or from 300 m,
    passes."""
    fence, frame = square()
    p = pos(frame, 32, 45)
    west = VehiclePosition(p.t_ns, "v1", p.lat, p.lon, 100.0, 40.0, ve_mps=-20.0, heading_deg=270.0)
    east = VehiclePosition(p.t_ns, "v1", p.lat, p.lon, 100.0, 40.0, ve_mps=20.0, heading_deg=90.0)
    wing = safety.fixed_wing_of(FIXED_WING, (0.0, 0.0))
    assert bool(cand.reversal_near((32.0, 45.0), -math.pi / 2, np.array([[0.0, 0.0]]), wing)[0])
    assert "S-turn" in (safety.path_reason(west, [at(frame, 0, 0)], fence, 30, 50, FIXED_WING) or "")
    assert safety.path_reason(east, [at(frame, 0, 0)], fence, 30, 50, FIXED_WING) is None
    far = pos(frame, 32, 345)
    from_far = VehiclePosition(far.t_ns, "v1", far.lat, far.lon, 100.0, 40.0, ve_mps=-20.0, heading_deg=270.0)
    assert not bool(cand.reversal_near((32.0, 345.0), -math.pi / 2, np.array([[0.0, 0.0]]), wing)[0])
    assert safety.path_reason(from_far, [at(frame, 0, 0)], fence, 30, 50, FIXED_WING) is None

"""Issue 24 item 1: ingest's command gate refuses, with a reason, every command outside the envelope (each rule), and
a property test: random commands inside and outside random fences (star-shaped polygons with a no-go zone, at any
latitude, across the antimeridian) -- none outside is ever accepted, checked against a second implementation
(winding number and a densely sampled path, plain Python), and one inside with the aircraft at the centre always is."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from rssiloc.schemas.messages import GuidanceCommand
from rssiloc.services.ingest.gate import Envelope, Gate
from rssiloc.services.runtime.airframes import FIXED_WING, MULTIROTOR
from rssiloc.services.runtime.geo.fence import Fence, parse_fence
from rssiloc.services.runtime.geo.frame import LocalFrame
from tests.support.fences import box

S = 1_000_000_000
T0 = 1_700_000_000 * S
LAT0, LON0 = 40.8, 29.36
FENCE = parse_fence(box(LAT0, LON0, 500.0))
HERE = (T0, LAT0, LON0)
DLAT = 100.0 / 111_320.0  # 100 m north


def cmd(seq: int = 1, lat: float = LAT0 + DLAT, lon: float = LON0, alt: float = 40.0, radius: float = 0.0,
        speed: float | None = 8.0, vehicle: str = "v1") -> GuidanceCommand:
    return GuidanceCommand(T0, vehicle, seq, lat, lon, alt, radius, speed, 0)


def gate(airframe: str | None = None, fence: Fence = FENCE, **kw: float) -> Gate:
    af = {"fixed-wing": FIXED_WING, "multirotor": MULTIROTOR, None: None}[airframe]
    return Gate(Envelope(fence, 20.0, 100.0, af), **kw)  # type: ignore[arg-type]


def reason(g: Gate, c: GuidanceCommand, here: tuple[int, float, float] | None = HERE, now: int = T0,
           fixed_wing: bool = False) -> str | None:
    r = g.admit(c, now) or g.check(c, here, now, fixed_wing)
    return None if r is None else r.reason


def test_a_command_inside_the_envelope_passes() -> None:
    assert reason(gate(), cmd()) is None


@pytest.mark.parametrize(("c", "why"), [
    (cmd(lat=LAT0 + 6 * DLAT), "outside_fence"),  # 600 m north of the centre of a 1 km box
    (cmd(lat=-LAT0, lon=LON0 - 180.0), "outside_fence"),  # the antipode
    (cmd(alt=20_000.0), "altitude"),
    (cmd(alt=-1000.0), "altitude"),
    (cmd(alt=19.9), "altitude"),
    (cmd(speed=1e30), "speed"),
    (cmd(speed=20.5), "speed"),  # the multirotor's 20 m/s
    (cmd(speed=1e39), "not_finite"),  # beyond float32: MAVLink's packing would overflow
    (cmd(radius=1e39), "not_finite"),
    (cmd(speed=math.inf), "not_finite"),
    (cmd(radius=450.0), "loiter_circle"),  # a 450 m circle about a point 100 m off centre leaves a 500 m half-box
])
def test_each_rule_refuses_with_its_reason(c: GuidanceCommand, why: str) -> None:
    assert reason(gate(), c) == why


def test_a_fixed_wing_by_its_mav_type_or_by_flag() -> None:
    assert reason(gate(), cmd(speed=10.0), fixed_wing=True) == "speed"  # below its 15 m/s stall margin
    assert reason(gate(), cmd(speed=18.0, radius=40.0), fixed_wing=True) == "loiter"  # tighter than its ~58 m turn
    assert reason(gate(), cmd(seq=3, speed=18.0, radius=0.0), fixed_wing=True) is None  # its 60 m default circle
    assert reason(gate("fixed-wing"), cmd(speed=10.0), fixed_wing=False) == "speed"  # --airframe overrides MAV_TYPE
    assert reason(gate("multirotor"), cmd(speed=10.0), fixed_wing=True) is None


def test_the_path_from_the_aircraft_must_stay_inside_a_concave_fence() -> None:
    # a U: the two arms' tips are both inside, the straight line between them crosses the notch
    u = [[0, 0], [300, 0], [300, 400], [200, 400], [200, 100], [100, 100], [100, 400], [0, 400], [0, 0]]
    frame = LocalFrame(LAT0, LON0)
    lat, lon = frame.to_geodetic([p[0] for p in u], [p[1] for p in u])
    fence = parse_fence({"type": "Polygon", "coordinates": [[[float(b), float(a)] for a, b in zip(lat, lon,
                                                                                                    strict=True)]]})
    (tip_lat,), (tip_lon,) = frame.to_geodetic([50.0], [350.0])
    (to_lat,), (to_lon,) = frame.to_geodetic([250.0], [350.0])
    g = gate(fence=fence)
    assert reason(g, cmd(lat=to_lat, lon=to_lon), here=(T0, tip_lat, tip_lon)) == "path"
    (mid_lat,), (mid_lon,) = frame.to_geodetic([250.0], [50.0])
    assert reason(g, cmd(seq=2, lat=to_lat, lon=to_lon), here=(T0, mid_lat, mid_lon)) is None


def test_a_target_in_a_no_go_zone_or_a_path_through_one_is_refused() -> None:
    fc = {"type": "FeatureCollection", "features": [
        box(LAT0, LON0, 500.0),
        {**box(LAT0 + 2 * DLAT, LON0, 50.0), "properties": {"rssiloc": "no-go"}}]}
    g = gate(fence=parse_fence(fc))
    assert reason(g, cmd(seq=1, lat=LAT0 + 2 * DLAT)) == "outside_fence"
    assert reason(g, cmd(seq=2, lat=LAT0 + 4 * DLAT)) == "path"  # straight through the zone
    assert reason(g, cmd(seq=3, lat=LAT0 - 2 * DLAT)) is None


def test_no_fix_or_an_old_fix_is_refused() -> None:
    assert reason(gate(), cmd(), here=None) == "no_position"
    assert reason(gate(), cmd(), here=(T0 - 6 * S, LAT0, LON0)) == "position_stale"


def test_the_sequence_strictly_increases_per_source() -> None:
    g = gate()
    assert reason(g, cmd(seq=5)) is None
    assert reason(g, cmd(seq=5)) == "replay"  # the same command again
    assert reason(g, cmd(seq=4)) == "replay"
    assert reason(g, cmd(seq=6)) is None
    assert g.admit(msgspec.structs.replace(cmd(seq=1), source="planner-b"), T0) is None  # its own sequence
    assert reason(g, cmd(seq=1, vehicle="v2")) is None  # and another vehicle


def test_an_unfit_command_uses_no_sequence_number() -> None:
    g = gate()
    assert reason(g, cmd(seq=7, speed=1e39)) == "not_finite"
    assert reason(g, cmd(seq=7)) is None


def test_the_rate_is_limited_in_source_time() -> None:
    g = gate(rate_hz=1.0, burst=3)
    got = [reason(g, cmd(seq=i)) for i in range(1, 6)]  # five at one source instant
    assert got == [None, None, None, "rate", "rate"]
    assert g.admit(cmd(seq=6), T0 + S // 2) is not None  # half a token
    assert g.admit(cmd(seq=7), T0 + S) is None  # one more second of the aircraft's clock: one more token
    assert g.admit(cmd(seq=8), T0 - 3600 * S) is not None  # a clock that went back refills nothing...
    assert g.admit(cmd(seq=9), T0 - 3599 * S) is None  # ...and refills from there: it never freezes


# -- property: random fences, random commands ------------------------------------------------------------------------
def _winding_inside(p: tuple[float, float], ring: np.ndarray) -> bool:
    """The second implementation: the winding number of a closed ring (V, 2) about p, plain Python."""
    wn = 0
    x, y = p
    for (x1, y1), (x2, y2) in zip(ring[:-1].tolist(), ring[1:].tolist(), strict=True):
        cross = (x2 - x1) * (y - y1) - (x - x1) * (y2 - y1)
        if y1 <= y < y2 and cross > 0:
            wn += 1
        elif y2 <= y < y1 and cross < 0:
            wn -= 1
    return wn != 0


def _allowed(fence: Fence, xy: tuple[float, float]) -> bool:
    return _winding_inside(xy, fence.rings_xy[0]) and not any(_winding_inside(xy, h) for h in fence.rings_xy[1:])


@st.composite
def scenes(draw: st.DrawFn) -> tuple[Fence, LocalFrame, float]:
    lat0 = draw(st.floats(-70.0, 70.0))
    lon0 = draw(st.sampled_from([-179.999, 179.999, 0.0])) + draw(st.floats(-0.5, 0.5))
    lon0 = (lon0 + 180.0) % 360.0 - 180.0
    frame = LocalFrame(lat0, lon0)
    n = draw(st.integers(3, 20))
    radii = draw(st.lists(st.floats(200.0, 2000.0), min_size=n, max_size=n))
    angles = np.sort(np.array(draw(st.lists(st.floats(0.0, 1.0), min_size=n, max_size=n, unique=True)))) * 2 * np.pi
    x, y = np.array(radii) * np.cos(angles), np.array(radii) * np.sin(angles)
    hole = draw(st.booleans())
    features = [_polygon(frame, x, y, {})]
    r_min = min(radii)
    if hole:  # a small no-go square inside the star's inner circle, off the centre
        c, h = 0.5 * r_min, 0.1 * r_min
        hx, hy = np.array([c - h, c + h, c + h, c - h]), np.array([-h, -h, h, h])
        features.append(_polygon(frame, hx, hy, {"rssiloc": "no-go"}))
    try:
        fence = parse_fence({"type": "FeatureCollection", "features": features})
    except ValueError:
        assume(False)
        raise
    return fence, frame, r_min


def _polygon(frame: LocalFrame, x: np.ndarray, y: np.ndarray, props: dict[str, str]) -> dict[str, object]:
    lat, lon = frame.to_geodetic(np.append(x, x[0]), np.append(y, y[0]))
    ring = [[float(b), float(a)] for a, b in zip(lat, lon, strict=True)]
    ring[-1] = ring[0]
    return {"type": "Feature", "properties": props, "geometry": {"type": "Polygon", "coordinates": [ring]}}


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(scene=scenes(), target=st.tuples(st.floats(-1500.0, 1500.0), st.floats(-1500.0, 1500.0)),
       here=st.tuples(st.floats(-2500.0, 2500.0), st.floats(-2500.0, 2500.0)), at_centre=st.booleans(),
       radius=st.sampled_from([0.0, 0.0, 60.0, 150.0, 400.0]), alt=st.sampled_from([40.0, 40.0, 10.0, 150.0]))
def test_no_command_outside_a_random_fence_is_ever_accepted(scene: tuple[Fence, LocalFrame, float],
                                                            target: tuple[float, float], here: tuple[float, float],
                                                            at_centre: bool, radius: float, alt: float) -> None:
    fence, frame, _ = scene
    if at_centre:
        here = (0.0, 0.0)
    (t_lat,), (t_lon,) = frame.to_geodetic([target[0]], [target[1]])
    (h_lat,), (h_lon,) = frame.to_geodetic([here[0]], [here[1]])
    c = cmd(lat=float(t_lat), lon=float(((t_lon + 180.0) % 360.0) - 180.0), speed=None, radius=radius, alt=alt)
    accepted = reason(Gate(Envelope(fence, 20.0, 100.0)), c, here=(T0, float(h_lat), float(h_lon))) is None
    a, b = fence.to_local(h_lat, h_lon)[0], fence.to_local(c.lat, c.lon)[0]
    path = [tuple(a + (b - a) * t) for t in np.linspace(0.0, 1.0, 201)]
    turn = np.linspace(0.0, 2 * np.pi, 73)
    circle = [(b[0] + radius * math.cos(t), b[1] + radius * math.sin(t)) for t in turn] if radius else []
    inside = all(_allowed(fence, p) for p in path + circle) and 20.0 <= alt <= 100.0
    event("accepted" if accepted else "inside, refused" if inside else "outside, refused")
    if accepted:
        assert inside, f"accepted a command whose path leaves the fence: {c} from {h_lat}, {h_lon}"
    # the star is seen whole from its centre: a target well inside (>= 1 m + its loiter radius from every edge, in the
    # band) is accepted from there
    hole_clear = len(fence.rings_xy) == 1
    clear = bool(fence.points_inside_xy(b[None, :], 1.0 + radius)[0])  # the circle too
    if at_centre and clear and hole_clear and alt == 40.0 and _allowed(fence, tuple(a)):
        assert accepted, f"refused a command inside the fence, seen from its centre: {c}"

"""Named scenarios: site, aircraft, wind, radio environment, transmitters, beacon and flight plan, by seed.

Entry: `build(name, seed, world)` -> `Scenario`: demo, gtu-sim, gtu-flight, konya, line, afar, afar-twin, afar-hover.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rssiloc.services.runtime.geo.frame import LocalFrame
from rssiloc.services.simulator import plan as P
from rssiloc.services.simulator import worlds as W
from rssiloc.services.simulator.channel import Link, friis_p0_dbm
from rssiloc.services.simulator.flight import Airframe, Wind
from rssiloc.services.simulator.gps import GpsModel
from rssiloc.services.simulator.guidance import GATE_LOITER_M
from rssiloc.services.simulator.multirotor import Multirotor
from rssiloc.services.simulator.sensor import SensorModel

BEACON_CHANNEL = 7
DEFAULT_T0 = "2024-05-01T09:00:00Z"
GTU = (40.8060, 29.3590, 130.0)  # Gebze Technical University campus: lat, lon, ground MSL m
KONYA = (37.9800, 32.5600, 1030.0)  # Konya 3rd Main Jet Base
LAKE_WHEELER = (35.7274, -78.6960, 100.0)  # AERPAW's Lake Wheeler Road field labs, Raleigh NC
FENCE_MARGIN_M = 150.0  # a fixed-wing scenario's fence: every leg and the survey square, this much beyond


def channel_freq_hz(channel: int) -> float:
    """433 MHz ISM band, 200 kHz apart (the SI4463 measures a 12.5 kHz channel at each)."""
    return 433.1e6 + 0.2e6 * channel


@dataclass(frozen=True)
class Environment:
    """The radio environment and the transmitter hardware of a scenario."""

    n: float
    sigma_db: float
    corr_m: float
    fading: str = "rician"
    k_factor: float = 6.0
    n_jitter: float = 0.0  # std of the per-transmitter exponent around n (site heterogeneity)
    p0_tolerance_db: float = 0.3  # std of unit-to-unit transmit power
    pt_dbm: float = 10.0
    gt_dbi: float = 2.15
    gr_dbi: float = 2.15
    tx_height_m: float = 1.5
    nlos_count: int = 0  # NLOS patches per transmitter
    nlos_radius_m: tuple[float, float] = (25.0, 70.0)
    nlos_loss_db: tuple[float, float] = (8.0, 18.0)
    antenna_pattern: bool = False


@dataclass
class Scenario:
    name: str
    seed: int
    home: tuple[float, float, float]  # lat, lon deg, ground MSL m
    plan: P.Plan
    links: list[Link]
    airframe: Airframe | Multirotor = field(default_factory=Airframe)
    wind: Wind = field(default_factory=Wind)
    gps: GpsModel = field(default_factory=GpsModel)
    sensor: SensorModel = field(default_factory=SensorModel)
    t0_iso: str = DEFAULT_T0
    area: tuple[float, float, float] = (0.0, 0.0, 0.0)  # survey square: centre x, y and half side, m
    airframe_kind: str = "fixed-wing"  # "fixed-wing" (Airframe) or "multirotor" (Multirotor)
    time_budget_s: float | None = None  # the flight's length when none is asked for (None: the whole plan)
    fence: tuple[tuple[float, float], ...] = ()  # the flight box, local x, y m (counter-clockwise; () : derived)
    target_box: tuple[float, float, float, float] | None = None  # where targets may be: x0, y0, x1, y1 m
    world: W.World | None = None  # the radio world it was put in (in_world), None: the scenario's own channel

    @property
    def beacon(self) -> Link:
        return next(link for link in self.links if link.role == "beacon")

    @property
    def targets(self) -> list[Link]:
        return [link for link in self.links if link.role == "target"]


@dataclass(frozen=True)
class Streams:
    """Independent random streams, so that changing one part (e.g. the survey) leaves the others unchanged."""

    placement: np.random.Generator
    plan: np.random.Generator
    flight: np.random.Generator
    gps: np.random.Generator
    shadowing: np.random.Generator
    fading: np.random.Generator

    @classmethod
    def from_seed(cls, seed: int) -> Streams:
        return cls(*(np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(6)))


def _link(env: Environment, rng: np.random.Generator, channel: int, x: float, y: float, role: str,
          patches: tuple[tuple[float, float, float, float], ...] = ()) -> Link:
    freq = channel_freq_hz(channel)
    pt = env.pt_dbm + float(rng.normal(0.0, env.p0_tolerance_db))
    n = env.n + (float(rng.normal(0.0, env.n_jitter)) if env.n_jitter else 0.0)
    return Link(channel=channel, x=x, y=y, height_m=env.tx_height_m,
                p0_dbm=friis_p0_dbm(pt, env.gt_dbi, env.gr_dbi, freq, 100.0), n=n, sigma_db=env.sigma_db,
                shadowing_corr_m=env.corr_m, fading=env.fading, k_factor=env.k_factor, freq_hz=freq, pt_dbm=pt,
                nlos_patches=patches, antenna_pattern=env.antenna_pattern, role=role)


def _place_targets(rng: np.random.Generator, count: int, area: tuple[float, float, float], min_sep_m: float,
                   avoid: tuple[float, float]) -> list[tuple[float, float]]:
    """Uniform in the inner 70 % of the survey square, at least `min_sep_m` from each other and the beacon."""
    cx, cy, half = area
    pts: list[tuple[float, float]] = []
    while len(pts) < count:
        px, py = (float(v) for v in rng.uniform(-0.7 * half, 0.7 * half, 2))
        cand = (cx + px, cy + py)
        if all(math.dist(cand, q) >= min_sep_m for q in [*pts, avoid]):
            pts.append(cand)
    return pts


def _patches(env: Environment, rng: np.random.Generator, area: tuple[float, float, float],
             ) -> tuple[tuple[float, float, float, float], ...]:
    cx, cy, half = area
    out = []
    for _ in range(env.nlos_count):
        px, py = rng.uniform(-half, half, 2)
        out.append((float(cx + px), float(cy + py), float(rng.uniform(*env.nlos_radius_m)),
                    float(rng.uniform(*env.nlos_loss_db))))
    return tuple(out)


def _links(env: Environment, st: Streams, n_targets: int, area: tuple[float, float, float], min_sep_m: float,
           beacon_xy: tuple[float, float]) -> list[Link]:
    links = [_link(env, st.placement, ch, x, y, "target", _patches(env, st.placement, area))
             for ch, (x, y) in enumerate(_place_targets(st.placement, n_targets, area, min_sep_m, beacon_xy))]
    links.append(_link(env, st.placement, BEACON_CHANNEL, *beacon_xy, "beacon", _patches(env, st.placement, area)))
    return links


def demo(seed: int) -> Scenario:
    st = Streams.from_seed(seed)
    env = Environment(n=2.2, sigma_db=3.0, corr_m=40.0, k_factor=6.0)
    area = (350.0, 350.0, 350.0)
    beacon = (-250.0, 100.0)
    alt = 100.0
    plan = P.Plan(
        takeoff=P.Takeoff(alt, 0.0),
        first_loiter=P.Loiter(beacon[0] + 110.0, beacon[1], 150.0, alt, 2.0, first=True),
        survey=tuple(P.lawnmower(area[0], area[1], 700.0, 700.0, 175.0, alt)),
        land=P.Land(0.0, 0.0, 0.0), patterns=("lawnmower",))
    return Scenario("demo", seed, GTU, plan, _links(env, st, 1, area, 150.0, beacon),
                    wind=Wind(3.0, 240.0, 0.8), area=area)


def gtu_sim(seed: int) -> Scenario:
    st = Streams.from_seed(seed)
    env = Environment(n=2.0, sigma_db=2.0, corr_m=50.0, k_factor=10.0)
    half = math.sqrt(math.pi * 1e6) / 2.0  # pi km^2 square
    area = (0.0, 700.0, half)
    beacon = (-300.0, -250.0)
    alt = 100.0
    survey = [*P.lawnmower(area[0], area[1], 2 * half, 2 * half, 160.0, alt),
              *P.concentric(area[0], area[1], [400.0, 800.0], alt)]
    plan = P.Plan(P.Takeoff(alt, 0.0), P.Loiter(beacon[0] + 120.0, beacon[1], 180.0, alt, 2.0, first=True),
                  tuple(survey), P.Land(0.0, 0.0, 0.0), patterns=("lawnmower", "concentric"))
    return Scenario("gtu-sim", seed, GTU, plan, _links(env, st, 3, area, 250.0, beacon),
                    wind=Wind(3.0, 45.0, 0.8), area=area)


def gtu_flight(seed: int) -> Scenario:
    st = Streams.from_seed(seed)
    env = Environment(n=2.8, sigma_db=6.0, corr_m=25.0, k_factor=3.0, n_jitter=0.15, nlos_count=18,
                      antenna_pattern=True)
    half = math.sqrt(0.95e6) / 2.0
    area = (100.0, 450.0, half)
    beacon = (-200.0, -150.0)
    alt = 80.0
    targets_rng = st.plan
    survey = [*P.racetrack(area[0], area[1], 1.6 * half, 1.0 * half, 3, alt),
              *P.random_waypoints(targets_rng, area[0], area[1], 0.9 * half, 10, alt),
              *P.loiter_at_points([(area[0] + float(a), area[1] + float(b))
                                   for a, b in targets_rng.uniform(-0.6 * half, 0.6 * half, (3, 2))], 90.0, alt)]
    plan = P.Plan(P.Takeoff(alt, 0.0), P.Loiter(beacon[0] + 100.0, beacon[1], 130.0, alt, 2.0, first=True),
                  tuple(survey), P.Land(0.0, 0.0, 0.0), patterns=("racetrack", "random", "loiter-at-points"))
    return Scenario("gtu-flight", seed, GTU, plan, _links(env, st, 2, area, 200.0, beacon),
                    wind=Wind(5.0, 300.0, 1.5), area=area)


def konya(seed: int) -> Scenario:
    st = Streams.from_seed(seed)
    env = Environment(n=2.1, sigma_db=3.0, corr_m=120.0, k_factor=15.0, n_jitter=0.05, pt_dbm=14.0,
                      antenna_pattern=True)
    half = math.sqrt(70.51e6) / 2.0
    area = (0.0, 4500.0, half)
    beacon = (-500.0, -400.0)
    alt = 250.0
    plan = P.Plan(P.Takeoff(alt, 0.0), P.Loiter(beacon[0] + 200.0, beacon[1], 250.0, alt, 2.0, first=True),
                  tuple(P.lawnmower(area[0], area[1], 2 * half, 2 * half, 1200.0, alt, speed_mps=22.0)),
                  P.Land(0.0, 0.0, 0.0, approach_m=900.0), patterns=("lawnmower",))
    return Scenario("konya", seed, KONYA, plan, _links(env, st, 3, area, 1500.0, beacon),
                    wind=Wind(6.0, 20.0, 1.2), area=area)


def line(seed: int) -> Scenario:
    """Every leg on the east-west line through home: take-off, first loiter and landing on it too, so the only
    evidence of a target's side of the line is the loiter's and the turns' few hundred metres (none, in practice)."""
    st = Streams.from_seed(seed)
    env = Environment(n=2.0, sigma_db=3.0, corr_m=50.0, k_factor=10.0)
    area = (0.0, 0.0, 1000.0)
    beacon = (-1800.0, 120.0)
    alt = 100.0
    plan = P.Plan(P.Takeoff(alt, 90.0), P.Loiter(-1800.0, 0.0, 150.0, alt, 1.0, first=True),
                  (P.Waypoint(2000.0, 0.0, alt),), P.Land(0.0, 0.0, 90.0), patterns=("line",))
    return Scenario("line", seed, GTU, plan, _links(env, st, 3, area, 250.0, beacon),
                    wind=Wind(3.0, 0.0, 0.8), area=area)


# afar's geometry (local frame, m from home): the flight box the aircraft must stay in and the box the rover is in
AFAR_FLIGHT_BOX = (-150.0, -20.0, 150.0, 250.0)  # x0, y0, x1, y1: 300 x 270 m, home near its south edge
AFAR_ROVER_BOX = (-100.0, -10.0, 180.0, 275.0)  # 280 x 285 m: its east and north strips lie outside the flight box
AFAR_ALT_M = 40.0
AFAR_BUDGET_S = 600.0
AFAR_LINE_SPACING_M = 30.0
AFAR_INSET_M = 15.0  # the lawnmower's outer lines this far inside the flight box


# gtu-flight's radio environment; NLOS patches at about its density (18 per 0.95 km^2) over a 400 m square
AFAR_CAMPUS = Environment(n=2.8, sigma_db=6.0, corr_m=25.0, k_factor=3.0, n_jitter=0.15, nlos_count=3,
                          antenna_pattern=True)
# the four AERPAW AFAR runs' environment, `python -m bench.bench_afar_environment`: n 1.93/2.10/2.27 (run53's 0.85
# fits no log-distance model), residual sd 0.6-1.7 dB (median 1.5; run53 3.9), the best-sampled run's correlation
# 20 m; no NLOS structure in any run. Fading and the antenna as on the campus (our sensor, our airframe).
AFAR_TWIN = Environment(n=2.0, sigma_db=1.5, corr_m=20.0, k_factor=3.0, n_jitter=0.17, antenna_pattern=True)


def _afar(seed: int, name: str, hover: bool, env: Environment = AFAR_CAMPUS) -> Scenario:
    """The AERPAW Find-a-Rover challenge's shape: one rover uniform in its box, the beacon by home (circled once
    for calibration), a 30 m lawnmower over the flight box at 40 m; `hover`: then hold at its last point."""
    st = Streams.from_seed(seed)
    x0, y0, x1, y1 = AFAR_FLIGHT_BOX
    rx0, ry0, rx1, ry1 = AFAR_ROVER_BOX
    area = ((rx0 + rx1) / 2.0, (ry0 + ry1) / 2.0, 200.0)
    rover = (float(st.placement.uniform(rx0, rx1)), float(st.placement.uniform(ry0, ry1)))
    beacon = (-120.0, -5.0)
    links = [_link(env, st.placement, 0, *rover, "target", _patches(env, st.placement, area)),
             _link(env, st.placement, BEACON_CHANNEL, *beacon, "beacon", _patches(env, st.placement, area))]
    alt = AFAR_ALT_M
    survey: list[P.Leg] = list(P.lawnmower((x0 + x1) / 2.0, (y0 + y1) / 2.0, x1 - x0 - 2 * AFAR_INSET_M,
                                           y1 - y0 - 2 * AFAR_INSET_M, AFAR_LINE_SPACING_M, alt))
    if hover:
        last = survey[-1]
        assert isinstance(last, P.Waypoint)
        survey.append(P.Hover(last.x, last.y, alt, AFAR_BUDGET_S))
    plan = P.Plan(P.Takeoff(alt, 0.0), P.Loiter(beacon[0] + 25.0, beacon[1] + 25.0, 30.0, alt, 1.0, first=True),
                  tuple(survey), P.Land(0.0, 0.0, 0.0), patterns=("lawnmower", "hover") if hover else ("lawnmower",))
    fence = ((x0, y0), (x1, y0), (x1, y1), (x0, y1))
    return Scenario(name, seed, LAKE_WHEELER, plan, links, airframe=Multirotor(), wind=Wind(4.0, 225.0, 1.0),
                    area=area, airframe_kind="multirotor", time_budget_s=AFAR_BUDGET_S, fence=fence,
                    target_box=AFAR_ROVER_BOX)


def afar(seed: int) -> Scenario:
    return _afar(seed, "afar", hover=False)


def afar_twin(seed: int) -> Scenario:
    return _afar(seed, "afar-twin", hover=False, env=AFAR_TWIN)


def afar_hover(seed: int) -> Scenario:
    return _afar(seed, "afar-hover", hover=True)


SCENARIOS: dict[str, Callable[[int], Scenario]] = {
    "demo": demo, "gtu-sim": gtu_sim, "gtu-flight": gtu_flight, "konya": konya, "line": line,
    "afar": afar, "afar-hover": afar_hover, "afar-twin": afar_twin,
}


def fence_xy(sc: Scenario) -> tuple[tuple[float, float], ...]:
    """The scenario's flight box in the local frame (x, y m, counter-clockwise, not closed): its own, else the
    bounding box of home, the survey square, every leg (loiters with their radius) and the landing's approach
    gate circle, FENCE_MARGIN_M beyond."""
    if sc.fence:
        return sc.fence
    cx, cy, half = sc.area
    xs, ys = [cx - half, cx + half, 0.0], [cy - half, cy + half, 0.0]
    for leg in (sc.plan.first_loiter, *sc.plan.survey):
        if isinstance(leg, P.Takeoff):
            continue
        r = leg.radius_m if isinstance(leg, P.Loiter | P.Guided) else 0.0
        xs += [leg.x - r, leg.x + r]
        ys += [leg.y - r, leg.y + r]
    land = sc.plan.land  # the approach gate, where a too-high aircraft spirals down (guidance.GATE_LOITER_M)
    hd = math.radians(land.heading_deg)
    gx, gy = land.x - math.sin(hd) * land.approach_m, land.y - math.cos(hd) * land.approach_m
    xs += [gx - GATE_LOITER_M, gx + GATE_LOITER_M]
    ys += [gy - GATE_LOITER_M, gy + GATE_LOITER_M]
    x0, x1 = min(xs) - FENCE_MARGIN_M, max(xs) + FENCE_MARGIN_M
    y0, y1 = min(ys) - FENCE_MARGIN_M, max(ys) + FENCE_MARGIN_M
    return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))


def fence_of(scenario: str | Scenario, seed: int = 0) -> list[tuple[float, float]]:
    """The flight box of `scenario` as a closed GeoJSON ring: [(lon, lat), ...] degrees, RFC 7946 order
    (counter-clockwise, the first point repeated last)."""
    sc = build(scenario, seed) if isinstance(scenario, str) else scenario
    frame = LocalFrame(sc.home[0], sc.home[1])
    pts = fence_xy(sc)
    lat, lon = frame.to_geodetic([p[0] for p in pts], [p[1] for p in pts])
    ring = [(float(lo), float(la)) for la, lo in zip(lat, lon, strict=True)]
    return [*ring, ring[0]]


def fence_geojson(scenario: str | Scenario, seed: int = 0) -> dict[str, object]:
    """The flight box as a GeoJSON Feature with a Polygon (what `rssiloc planner --fence` reads)."""
    name = scenario if isinstance(scenario, str) else scenario.name
    return {"type": "Feature", "properties": {"name": f"{name} flight box"},
            "geometry": {"type": "Polygon", "coordinates": [[list(p) for p in fence_of(scenario, seed)]]}}


def build(name: str, seed: int = 0, world: str | None = None) -> Scenario:
    """Scenario `name` for `seed`; with `world`, in that world family's channel (in_world)."""
    try:
        sc = SCENARIOS[name](seed)
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; choose from {', '.join(SCENARIOS)}") from None
    return sc if world is None else in_world(sc, world)


def in_world(sc: Scenario, family: str) -> Scenario:
    """`sc` with its channel drawn from world family `family` for its seed (worlds.py): every link's propagation,
    the targets moved outside the flight box by the world's `outside_m`, the sensor's receiver faults."""
    w = W.draw(family, sc.seed, sc.area)
    box_pts = fence_xy(sc)
    box = (min(p[0] for p in box_pts), min(p[1] for p in box_pts), max(p[0] for p in box_pts),
           max(p[1] for p in box_pts))
    links = []
    for link in sc.links:
        moved = W.world_link(link, w)
        if link.role == "target" and w.outside_m > 0.0:
            x, y = W.pushed_outside(link.x, link.y, box, w.outside_m)
            moved = dataclasses.replace(moved, x=x, y=y)
        links.append(moved)
    s = sc.sensor
    sensor = dataclasses.replace(
        s, ceiling_dbm=s.ceiling_dbm if w.ceiling_dbm is None else w.ceiling_dbm,
        step_db=s.step_db if w.step_db is None else w.step_db, agc_threshold_dbm=w.agc_threshold_dbm,
        agc_step_db=w.agc_step_db, dropout_fraction=w.dropout_fraction, dropout_burst_s=w.dropout_burst_s,
        dropout_seed=w.dropout_seed)
    return dataclasses.replace(sc, name=f"{sc.name}_{family}", links=links, sensor=sensor, world=w)

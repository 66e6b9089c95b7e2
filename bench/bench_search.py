"""Closed-loop search: the information planner against the lawnmower survey and AERPAW's sample hill-climb.

    OMP_NUM_THREADS=1 .venv/bin/python -m bench.bench_search [--seeds 50] [--scenarios afar,gtu-sim]
        [--strategies info,lawnmower,hill-climb] [--jobs 2] [--every 10] [--save F] [--load F ...]

Each flight is flown in-process: the simulator's LiveFlight (the same code `rssiloc simulate` runs) steps the
aircraft and its sensor; every sample goes to the estimator's engine (`Estimator`, ml, as the live estimator runs it,
an estimate every `--every` samples of a channel); once a second of source time the planner's state machine
(services/planner/machine.py: the fence and altitude gate, the GUIDED gate, the command interval, found and the
hand-back, exactly as `rssiloc planner --engage` runs it) asks the strategy for the next waypoint, and its command
goes to LiveFlight.command as ingest would send it (accepted only in GUIDED). The simulated pilot switches to GUIDED
GUIDED_AFTER_S into the flight. The lawnmower is the scenario's own survey, never GUIDED; the hill-climb is
services/planner/baselines.HillClimb behind the same state machine. Every strategy is scored on the same ml
estimates of its own samples.

Figures (per target transmitter, seeds x targets): the ml estimate's error at 3 and 10 minutes after the flight's
start (the take-off included), its 95% region's coverage (error <= radius95_m) at both marks, the time to verified
found (the first estimate with radius95_m <= 20 m AND a true error <= 20 m), the time each strategy's median error
first reaches the lawnmower's 10-minute median, fence violations (the true position outside the fence at a fix while the
autopilot is GUIDED), commands sent and refused by the autopilot, and the wall time per flight.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing import Pool
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")  # process start, before numpy loads

import numpy as np

from rssiloc.schemas.messages import AutopilotState, Estimate, GuidanceAck, RssiSample, VehiclePosition, Waypoint
from rssiloc.services.estimator.engine import EngineConfig, Estimator, Rejected
from rssiloc.services.planner import strategies
from rssiloc.services.planner.baselines import HillClimb
from rssiloc.services.planner.machine import Inputs, Planner, PlannerConfig
from rssiloc.services.planner.search_state import ChannelView, Decision, SampleTrack, SearchState
from rssiloc.services.runtime.airframes import AIRFRAMES
from rssiloc.services.runtime.geo.fence import Fence, parse_fence
from rssiloc.services.runtime.geo.frame import haversine_m
from rssiloc.services.simulator.worlds import FAMILIES

NS = 1_000_000_000
BUDGET_S = 600.0  # the challenge's 10 minutes
MARKS_S = (180.0, 600.0)
FOUND_R_M = 20.0
PLAN_EVERY_S = 2.0  # the planner steps every 2 s of source time (the command interval)
TRACE = os.environ.get("BENCH_SEARCH_TRACE") == "1"  # print every planning step
GRID_S = np.arange(10.0, BUDGET_S + 1.0, 10.0)  # the median-error curve's times
SCENARIO_SETUP = {  # airframe, altitude above home m, the pilot's switch to GUIDED (s into the flight)
    "afar": ("multirotor", 40.0, 20.0),
    "afar-twin": ("multirotor", 40.0, 20.0),
    "gtu-sim": ("fixed-wing", 100.0, 60.0),
}
# info: the planner as `rssiloc planner --engage` (hands back once every channel is found); info-refine: with
# --after-found refine (flies on shrinking the found regions until the budget)
# oracle-circle is no strategy but a reference: circling the TRUE transmitter at ORACLE_RADIUS_M from the switch to
# GUIDED on, it shows what ml makes of readings taken where they are most informative (not in the default set)
# survey: services/planner/coverage.py (the survey's coverage coarse to fine, then new ground about the estimate),
# with --after-found refine; explore-first: survey while a region is several places, then info (explore_first.py),
# with --after-found refine; lawnmower-cross is no strategy but a reference: the same survey (lines, spacing,
# extent) flown at right angles, so its paired ratio over the lawnmower is how far two equally good surveys of one
# world differ seed by seed (the spread any other path's ratio carries before it is better or worse)
STRATEGIES = ("info", "info-refine", "lawnmower", "hill-climb", "oracle-circle", "survey", "explore-first",
              "lawnmower-cross")
SURVEYS = ("lawnmower", "lawnmower-cross")  # flown as a mission, never GUIDED, the same at any estimate lag
DEFAULT_STRATEGIES = ("info", "info-refine", "lawnmower", "hill-climb")
ORACLE_RADIUS_M = 50.0


@dataclass
class Flight:
    """One flight's record: per target channel the estimate history (t s since start, error m, radius95 m);
    counters."""

    scenario: str
    seed: int
    strategy: str
    world: str = "none"
    lag_s: float = 0.0
    hist: dict[int, list[tuple[float, float, float]]] = field(default_factory=dict)
    violations: int = 0
    guided_fixes: int = 0
    sent: int = 0
    rejected: int = 0
    gate_refused: int = 0
    wall_s: float = 0.0
    declared_found: dict[int, float] = field(default_factory=dict)
    path_m: float | None = None  # distance flown over the ground, m (None: a record saved before it was kept)


def fence_for(scenario: str) -> Fence:
    """The scenario's flight box as the planner's fence (simulator.scenarios.fence_of: a (lon, lat) ring)."""
    from rssiloc.services.simulator.scenarios import fence_of

    ring = [list(map(float, p)) for p in fence_of(scenario)]
    if ring[0] != ring[-1]:
        ring.append(ring[0])
    return parse_fence({"type": "Polygon", "coordinates": [ring]})


@dataclass
class OracleCircle:
    """The reference above: a carrot ORACLE_AHEAD_RAD ahead on the circle about the truth (x, y m in the fence's
    frame), clamped EDGE_M inside the fence's box."""

    x: float
    y: float
    box: tuple[float, float, float, float]
    ahead_rad: float = 0.6
    edge_m: float = 15.0

    def __call__(self, state: SearchState, now_ns: int) -> Decision:
        here = state.fence.to_local(state.position.lat, state.position.lon)[0]
        a = math.atan2(float(here[1]) - self.y, float(here[0]) - self.x) + self.ahead_rad
        x0, y0, x1, y1 = self.box
        wx = min(max(self.x + ORACLE_RADIUS_M * math.cos(a), x0 + self.edge_m), x1 - self.edge_m)
        wy = min(max(self.y + ORACLE_RADIUS_M * math.sin(a), y0 + self.edge_m), y1 - self.edge_m)
        lat, lon = state.fence.frame.to_geodetic([wx], [wy])
        wp = Waypoint(float(lat[0]), float(lon[0]), state.alt_m, 0.0)
        return Decision([wp], min(state.channels) if state.channels else None, reason="oracle circle")


class _Tracks:
    """Per channel sample lists -> SampleTrack views for the planner."""

    def __init__(self) -> None:
        self.rows: dict[int, list[tuple[int, float, float, float, float, float]]] = {}

    def add(self, s: RssiSample) -> None:
        self.rows.setdefault(s.channel, []).append((s.t_ns, s.lat, s.lon, s.alt_m, s.rel_alt_m, s.rssi_dbm))

    def track(self, ch: int) -> SampleTrack:
        r = self.rows.get(ch)
        if not r:
            return SampleTrack.empty()
        a = np.array(r, dtype=float)
        return SampleTrack(np.array([x[0] for x in r], dtype=np.int64), a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5])


def crossed(sc: Any) -> Any:
    """Scenario `sc` with its lawnmower survey flown at right angles: passes along x (east) instead of y, the
    survey's extent and line spacing kept. ValueError for a survey that is not one plain lawnmower."""
    from rssiloc.services.simulator import plan as P

    legs = sc.plan.survey
    if not legs or not all(isinstance(leg, P.Waypoint) for leg in legs):
        raise ValueError(f"{sc.name}: its survey is not a plain lawnmower")
    xs, ys = np.array([leg.x for leg in legs]), np.array([leg.y for leg in legs])
    lines = np.unique(np.round(xs, 3))
    spacing = float(np.min(np.diff(lines))) if lines.size > 1 else float(np.ptp(ys))
    survey = P.lawnmower(float(xs.mean()), float(ys.mean()), float(np.ptp(ys)), float(np.ptp(xs)), spacing,
                         legs[0].alt_m, heading_deg=90.0, speed_mps=legs[0].speed_mps)
    return dataclasses.replace(sc, plan=dataclasses.replace(sc.plan, survey=tuple(survey)))


def fly(scenario: str, seed: int, strat: str, every: int = 10, world: str = "none", lag_s: float = 0.0,
        posterior_region: bool = True) -> Flight:
    """Fly one seed with one strategy (module docstring) in `world` (a world family, "none": the scenario's own
    channel), the planner seeing each estimate `lag_s` s of source time after the samples it was computed on."""
    from rssiloc.services.simulator.live import LiveFlight
    from rssiloc.services.simulator.scenarios import build

    t_wall = time.perf_counter()
    af_name, alt, guided_after = SCENARIO_SETUP[scenario]
    airframe = AIRFRAMES[af_name]
    sc = build(scenario, seed, None if world == "none" else world)
    fl = LiveFlight(crossed(sc) if strat == "lawnmower-cross" else sc, seed, airframe=af_name,
                    guided_after_s=None if strat in SURVEYS else guided_after,
                    duration_s=BUDGET_S + 1.0)
    t0 = fl.t_ns
    targets = {t.channel: t for t in fl.truth.transmitters if t.role == "target"}
    fence = fence_for(scenario)
    engine = Estimator(EngineConfig(site="gcs", methods=("ml",), every=every, channels=frozenset(targets),
                                    posterior_region=posterior_region))
    # the planner's own table (services/planner/strategies.py): info and info-refine are "info"
    choose: Callable[[SearchState, int], Decision] = strategies.make(
        strat if strat in ("survey", "explore-first") else "info")
    if strat == "hill-climb":
        choose = HillClimb(channel=min(targets)).choose
    if strat == "oracle-circle":
        tx = targets[min(targets)]
        tx_x, tx_y = fence.frame.to_local([tx.lat], [tx.lon])
        ring = fence.rings_xy[0]
        choose = OracleCircle(float(tx_x[0]), float(tx_y[0]), (float(ring[:, 0].min()), float(ring[:, 1].min()),
                                                              float(ring[:, 0].max()), float(ring[:, 1].max())))
    planner = Planner(PlannerConfig(vehicle="v1", fence=fence, airframe=airframe, alt_m=alt, alt_min_m=20.0,
                                    alt_max_m=max(100.0, alt), found_radius_m=FOUND_R_M, engage=True,
                                    time_budget_s=BUDGET_S,
                                    after_found="refine" if strat in ("info-refine", "survey", "explore-first")
                                    else "hand-back"),
                      choose)
    # a flight whose estimates carry the fit's local region is its own row (--no-posterior-region)
    label = strat if posterior_region else f"{strat}/local"
    rec = Flight(scenario, seed, label, world, lag_s, {c: [] for c in targets})
    pending: list[Estimate] = []  # estimates computed but not yet seen by the planner (lag_s)
    tracks = _Tracks()
    latest: dict[int, Estimate] = {}
    pos: VehiclePosition | None = None
    ap: AutopilotState | None = None
    first_sample: int | None = None
    last_xy: tuple[float, float] | None = None
    next_plan = t0
    while not fl.done and fl.t_ns - t0 <= BUDGET_S * NS:
        out = fl.step()
        now = out.t_ns
        for s in out.samples:
            if s.channel not in targets:
                continue
            first_sample = s.t_ns if first_sample is None else first_sample
            tracks.add(s)
            try:
                res = engine.on_sample(s)
            except Rejected:
                continue
            for e in res.estimates:
                pending.append(e)
                tx = targets[e.channel]
                err = float(haversine_m(e.lat, e.lon, tx.lat, tx.lon))
                r95 = e.radius95_m if e.radius95_m is not None else math.inf
                rec.hist[e.channel].append(((e.t_ns - t0) / NS, err, r95))
        if out.position is not None:
            pos = out.position
            here = fl.position_xy()[:2]
            rec.path_m = (rec.path_m or 0.0) + (math.dist(here, last_xy) if last_xy is not None else 0.0)
            last_xy = here
            if ap is not None and ap.guided:
                rec.guided_fixes += 1
                x, y, _h = fl.position_xy()  # the true position, not the noisy fix
                tla, tlo = fl.frame.to_geodetic([x], [y])
                outside = not fence.contains_point(float(tla[0]), float(tlo[0]))
                rec.violations += outside
                if TRACE and outside:
                    print(f"{(now - t0) / NS:6.0f} OUTSIDE the fence at ({x:.0f}, {y:.0f})")
        if out.autopilot is not None:
            ap = out.autopilot
        while pending and now - pending[0].t_ns >= lag_s * NS:  # the estimate reaches the planner lag_s later
            e = pending.pop(0)
            latest[e.channel] = e
        if strat in SURVEYS or now < next_plan:
            continue
        next_plan = now + int(PLAN_EVERY_S * NS)
        views = {c: ChannelView(c, latest.get(c), None, tracks.track(c)) for c in targets if c in tracks.rows}
        step = planner.step(Inputs(now, pos, ap, views, first_sample))
        if TRACE:
            print(f"{(now - t0) / NS:6.0f} {step.plan.state:>9} {'cmd' if step.command else '   '} "
                  f"{step.plan.reason} | at {_xy(fl.position_xy())} | wind {step.plan.wind_e_mps}, "
                  f"{step.plan.wind_n_mps}" + (f" | to {_xy(fence.to_local(step.command.lat, step.command.lon)[0])}"
                                               if step.command else ""))
        for c in step.plan.found:
            rec.declared_found.setdefault(c, (now - t0) / NS)
        if step.command is not None:
            ok, why = fl.command(step.command)
            rec.sent += 1
            rec.rejected += not ok
            planner.on_ack(GuidanceAck(t_ns=now, vehicle="v1", seq=step.command.seq,
                                       result="accepted" if ok else "rejected", command="mission-item",
                                       detail=why[:256] if why else None))
    rec.gate_refused = planner.refused
    rec.wall_s = time.perf_counter() - t_wall
    return rec


def _xy(p: Any) -> str:
    """(x, y) m as text."""
    return f"({float(p[0]):.0f}, {float(p[1]):.0f})"


# -- figures ----------------------------------------------------------------------------------------------------------
def at(hist: list[tuple[float, float, float]], t_s: float) -> tuple[float, float]:
    """(error m, radius95 m) of the newest estimate at t_s (inf, inf before any)."""
    best = (math.inf, math.inf)
    for t, err, r in hist:
        if t > t_s:
            break
        best = (err, r)
    return best


def verified_found_s(hist: list[tuple[float, float, float]]) -> float:
    """The first time an estimate had radius95 <= 20 m and a true error <= 20 m (inf: never)."""
    return next((t for t, err, r in hist if r <= FOUND_R_M and err <= FOUND_R_M), math.inf)


def _q(v: list[float], q: float) -> float:
    return float(np.quantile(np.asarray(v), q, method="inverted_cdf")) if v else math.nan


def _fmt(v: float) -> str:
    return "never" if math.isinf(v) else ("-" if math.isnan(v) else f"{v:.0f}")


def _km(flights: list[Flight]) -> str:
    """The mean distance flown (km) over the flights that kept it."""
    kept = [f.path_m for f in flights if f.path_m is not None]
    return f"{np.mean(kept) / 1000.0:.1f}" if kept else "n/a"


def paired_ratios(fs: list[Flight], lawns: list[Flight], st: str, mark_s: float = 600.0) -> list[float]:
    """Per (seed, channel) flown by both: `st`'s error at mark_s over the lawnmower's (the paired comparison)."""
    lawn = {(f.seed, c): at(h, mark_s)[0] for f in lawns for c, h in f.hist.items()}
    out = []
    for f in fs:
        if f.strategy != st:
            continue
        for c, h in f.hist.items():
            ref = lawn.get((f.seed, c))
            if ref is not None and math.isfinite(ref) and ref > 0:
                out.append(at(h, mark_s)[0] / ref)
    return out


def summarise(flights: list[Flight]) -> None:
    groups = sorted({(f.scenario, f.world, f.lag_s) for f in flights},
                    key=lambda g: (list(SCENARIO_SETUP).index(g[0]), g[1], g[2]))
    for sc, world, lag in groups:
        fs = [f for f in flights if (f.scenario, f.world, f.lag_s) == (sc, world, lag)]
        seeds = sorted({f.seed for f in fs})
        print(f"\n### {sc} ({SCENARIO_SETUP[sc][0]}), world {world}, estimate lag {lag:.0f} s, {len(seeds)} seeds, "
              f"seeds {seeds[0]}-{seeds[-1]}\n")
        print("| strategy | targets | median err 3 min m | p90 3 min | median err 10 min m | p90 10 min | "
              "cover 3 min | cover 10 min | verified found median s | found by 10 min | false found | "
              "time to lawnmower's final median s | fence violations (checks) | commands sent / rejected | "
              "gate refusals | wall s/flight | km flown |")
        print("|---" * 17 + "|")
        curves: dict[str, np.ndarray] = {}
        rows = []
        for st in STRATEGIES:
            g = [f for f in fs if f.strategy == st]
            if not g:
                continue
            hists = [h for f in g for h in f.hist.values()]
            errs = {m: [at(h, m)[0] for h in hists] for m in MARKS_S}
            cover = {m: [at(h, m)[0] <= at(h, m)[1] for h in hists if math.isfinite(at(h, m)[0])] for m in MARKS_S}
            vf = [verified_found_s(h) for h in hists]
            false_found = sum(1 for f in g for c, t in f.declared_found.items()
                              if at(f.hist[c], t)[0] > FOUND_R_M)
            curves[st] = np.array([_q([at(h, t)[0] for h in hists], 0.5) for t in GRID_S])
            rows.append((st, g, hists, errs, cover, vf, false_found))
        lawn = curves.get("lawnmower")
        goal = float(lawn[-1]) if lawn is not None else math.nan
        for st, g, hists, errs, cover, vf, false_found in rows:
            c = curves[st]
            hit = np.flatnonzero(c <= goal) if math.isfinite(goal) else np.array([], dtype=int)
            reach = float(GRID_S[hit[0]]) if hit.size else math.inf
            print(f"| {st} | {len(hists)} | {_fmt(_q(errs[180.0], 0.5))} | {_fmt(_q(errs[180.0], 0.9))} | "
                  f"{_fmt(_q(errs[600.0], 0.5))} | {_fmt(_q(errs[600.0], 0.9))} | "
                  f"{np.mean(cover[180.0]) if cover[180.0] else math.nan:.2f} | "
                  f"{np.mean(cover[600.0]) if cover[600.0] else math.nan:.2f} | {_fmt(_q(vf, 0.5))} | "
                  f"{sum(math.isfinite(v) for v in vf)}/{len(vf)} | {false_found} | {_fmt(reach)} | "
                  f"{sum(f.violations for f in g)} ({sum(f.guided_fixes for f in g)}) | "
                  f"{sum(f.sent for f in g)} / {sum(f.rejected for f in g)} | {sum(f.gate_refused for f in g)} | "
                  f"{np.mean([f.wall_s for f in g]):.1f} | {_km(g)} |")
        lawns = [f for f in flights if (f.scenario, f.world, f.strategy) == (sc, world, "lawnmower")]
        for st, *_rest in rows:
            ratios = paired_ratios(fs, lawns, st)
            if st != "lawnmower" and ratios:
                r = np.asarray(ratios)
                print(f"\n{st} / lawnmower at 10 min, paired: median {np.median(r):.2f}, "
                      f"p90 {np.quantile(r, 0.9):.2f}, worse by > 1.25x on {np.mean(r > 1.25):.0%} of {r.size}")
        breaches = [f"{f.strategy} seed {f.seed}: {f.violations}" for f in fs if f.violations]
        if breaches:
            print(f"\nfence violations by flight: {'; '.join(breaches)}")
        if lawn is not None:
            print(f"\nthe lawnmower's 10-minute median error: {goal:.1f} m; median error curve (every 60 s):")
            for st, c in curves.items():
                print(f"  {st:>10}: " + " ".join(f"{v:5.0f}" for v in c[5::6]))


def _flight_of(d: dict[str, Any]) -> Flight:
    """A Flight from its saved JSON (dict keys come back as strings)."""
    f = Flight(**{k: v for k, v in d.items() if k not in ("hist", "declared_found")})
    f.hist = {int(c): [(float(r[0]), float(r[1]), float(r[2])) for r in h] for c, h in d["hist"].items()}
    f.declared_found = {int(c): float(t) for c, t in d["declared_found"].items()}
    return f


def _run(job: tuple[str, int, str, int, str, float, bool]) -> Flight:
    return fly(*job)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_search", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=50, help="seeds 0..N-1 of each scenario (default 50)")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--scenarios", default="afar,gtu-sim")
    p.add_argument("--strategies", default=",".join(DEFAULT_STRATEGIES),
                   help=f"comma list of {', '.join(STRATEGIES)} (default: all but oracle-circle)")
    p.add_argument("--every", type=int, default=10, help="samples per ml estimate (default 10: one every 10 s)")
    p.add_argument("--jobs", type=int, default=1, help="flights in parallel processes (default 1)")
    p.add_argument("--worlds", default="none",
                   help="comma list of world families to fly each seed in (services/simulator/worlds.py; "
                        "none: the scenario's own channel, the default)")
    p.add_argument("--lags", default="0", help="comma list of estimate lags, s of source time (default 0)")
    p.add_argument("--no-posterior-region", dest="posterior_region", action="store_false",
                   help="the estimates carry ml's local (sandwich) region, not its posterior region "
                        "(rows STRATEGY/local)")
    p.add_argument("--save", type=Path, help="also write every flight's record here (JSON), for --load")
    p.add_argument("--load", type=Path, nargs="*", default=[],
                   help="summarise these saved records too (flights of other runs, e.g. the baselines)")
    args = p.parse_args(argv)
    scen = [s for s in args.scenarios.split(",") if s]
    strats = [s for s in args.strategies.split(",") if s]
    worlds = [w for w in args.worlds.split(",") if w]
    lags = [float(v) for v in args.lags.split(",") if v]
    bad = ([s for s in scen if s not in SCENARIO_SETUP] + [s for s in strats if s not in STRATEGIES]
           + [w for w in worlds if w != "none" and w not in FAMILIES])
    if bad:
        p.error(f"unknown scenario, strategy or world: {', '.join(bad)}")
    jobs = [(sc, seed, st, args.every, w, lag, args.posterior_region) for sc in scen for w in worlds for lag in lags
            for seed in range(args.first_seed, args.first_seed + args.seeds) for st in strats
            if not (st in SURVEYS and lag != lags[0])]  # a survey never reads an estimate: fly it once
    t0 = time.perf_counter()
    if args.jobs > 1:
        with Pool(args.jobs) as pool:
            flights = pool.map(_run, jobs, chunksize=1)
    else:
        flights = [_run(j) for j in jobs]
    if args.save is not None:
        args.save.write_text(json.dumps([dataclasses.asdict(f) for f in flights]))
    for path in args.load:
        flights += [_flight_of(d) for d in json.loads(path.read_text())]
    summarise(flights)
    print(f"\n{len(flights)} flights in {time.perf_counter() - t0:.0f} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Which point should ml report: its own fit, or a summary of its posterior region? An experiment (issue 23), kept
so its figures can be re-made: the Estimate carries ml's point; this asks whether the posterior's mean, its largest
place's centre or its densest cell (ml/region.py, under correlated shadowing) would be nearer the truth.

    OMP_NUM_THREADS=1 .venv/bin/python -m bench.bench_point_choice [--scenario afar] [--seeds 30] [--worlds all]
        [--data ../shared/data/afar-digital-twin] [--real ../shared/data/afar-real]

Simulated: each seed's own lawnmower in each world family (bench_worlds' flights), the engine's ml on the readings up
to 3 and 10 minutes. Real: the four AERPAW digital-twin runs and the real testbed flight, as bench_aerpaw estimates
them. Per point: the median error and the geometric mean of its error over ml's (paired, errors floored at 0.5 m).
The engine's ml call is wrapped to see the solution's region, which the Estimate does not carry whole. Prints
figures; without a real run's data it says so and exits bench.SKIPPED (3) after the simulated rows.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")  # process start, before numpy loads

import numpy as np

from bench import skipped
from bench.bench_aerpaw import DATA, EVERY, REAL, REAL_TRUTH, TRUTH
from rssiloc.services.estimator import engine
from rssiloc.services.estimator.engine import EngineConfig, Estimator
from rssiloc.services.estimator.ml import MLSolution
from rssiloc.services.estimator.paper import PaperParams
from rssiloc.services.offline.estimate import estimate_file
from rssiloc.services.runtime.geo.frame import LocalFrame
from rssiloc.services.simulator.api import simulate
from rssiloc.services.simulator.scenarios import build
from rssiloc.services.simulator.worlds import FAMILIES

MARKS_S = (180.0, 600.0)
POINTS = ("ml", "mean", "place", "mode")


@contextlib.contextmanager
def solutions() -> Iterator[list[MLSolution]]:
    """The engine's ml solutions, in the order it computed them, while the block runs."""
    seen: list[MLSolution] = []
    fit = engine.ml_estimate

    def wrapped(*args: Any, **kwargs: Any) -> MLSolution:
        sol = fit(*args, **kwargs)
        seen.append(sol)
        return sol

    engine.ml_estimate = wrapped
    try:
        yield seen
    finally:
        engine.ml_estimate = fit


def errors(sol: MLSolution, est_lat: float, est_lon: float, lat: float, lon: float) -> dict[str, float] | None:
    """Each point's distance (m) to the truth (lat, lon), the last Estimate at (est_lat, est_lon) being ml's point;
    None without a region."""
    reg = sol.region
    if reg is None or not reg.places:
        return None
    tx, ty = LocalFrame(est_lat, est_lon).to_local([lat], [lon])
    truth = (sol.x + float(tx[0]), sol.y + float(ty[0]))  # the solution's local frame, about its point
    pts = {"ml": (sol.x, sol.y), "mean": (reg.mean_x, reg.mean_y), "place": (reg.places[0].x, reg.places[0].y),
           "mode": (reg.mode_x, reg.mode_y)}
    return {k: math.hypot(x - truth[0], y - truth[1]) for k, (x, y) in pts.items()}


def simulated(scenario: str, seed: int, world: str | None) -> dict[float, list[dict[str, float]]]:
    """Per mark, per target: each point's error (the lawnmower's readings up to the mark)."""
    r = simulate(build(scenario, seed, world), seed)
    att = r.attitude_at_scans()
    t_s = (r.scans.t_ns - r.sim_truth.t0_ns) / 1e9
    out: dict[float, list[dict[str, float]]] = {m: [] for m in MARKS_S}
    for tx in (t for t in r.sim_truth.transmitters if t.role == "target"):
        ok = np.isfinite(r.scans.rssi_dbm[:, tx.channel])
        for mark in MARKS_S:
            rows = ok & (t_s <= mark)
            eng = Estimator(EngineConfig(site="gcs", methods=("ml",), every=10**9, channels=frozenset({tx.channel})))
            with solutions() as seen:
                eng.extend("1", tx.channel, r.scans.t_ns[rows], r.scans.lat[rows], r.scans.lon[rows],
                           r.scans.rel_alt_m[rows], r.scans.rssi_dbm[rows, tx.channel], att[rows])
                ests = eng.finish().estimates
            got = errors(seen[-1], ests[-1].lat, ests[-1].lon, tx.lat, tx.lon) if ests and seen else None
            if got is not None:
                out[mark].append(got)
    return out


def _row(label: str, rows: list[dict[str, float]]) -> str:
    med = " | ".join(f"{np.median([r[k] for r in rows]):.1f}" for k in POINTS)
    geo = " | ".join(f"{math.exp(np.mean([math.log(max(r[k], 0.5) / max(r['ml'], 0.5)) for r in rows])):.2f}"
                     for k in POINTS[1:])
    return f"| {label} | {len(rows)} | {med} | {geo} |"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_point_choice", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="afar")
    p.add_argument("--seeds", type=int, default=30)
    p.add_argument("--worlds", default="all", help="families, comma-separated ('none': the scenario's own); all")
    p.add_argument("--data", type=Path, default=DATA)
    p.add_argument("--real", type=Path, default=REAL)
    args = p.parse_args(argv)
    worlds = ["none", *FAMILIES] if args.worlds == "all" else args.worlds.split(",")
    print(f"| {args.scenario} world, mark | targets | median error m: {' | '.join(POINTS)} | geometric mean over ml's: "
          f"{' | '.join(POINTS[1:])} |")
    print("|---|---|" + "---|" * (2 * len(POINTS) - 1))
    for world in worlds:
        per: dict[float, list[dict[str, float]]] = {m: [] for m in MARKS_S}
        for seed in range(args.seeds):
            for mark, rows in simulated(args.scenario, seed, None if world == "none" else world).items():
                per[mark] += rows
        for mark in MARKS_S:
            if per[mark]:
                print(_row(f"{world}, {mark / 60:.0f} min", per[mark]), flush=True)
    runs = [(args.data / f"{run}.csv", run, truth) for run, truth in TRUTH.items()]
    runs += [(args.real / f"{run}.csv", f"{run} (REAL)", truth) for run, truth in REAL_TRUTH.items()]
    print("\n| AERPAW run | error m: " + " | ".join(POINTS) + " |\n|---|" + "---|" * len(POINTS))
    absent = [str(path) for path, _run, _truth in runs if not path.exists()]
    for path, run, (lat, lon) in runs:
        if not path.exists():
            continue
        cfg = EngineConfig(site="offline", methods=("ml",), every=EVERY, paper=PaperParams(m_a=50.0, every=EVERY))
        with solutions() as seen:
            ests, _rejected = estimate_file(path, cfg)
        got = errors(seen[-1], ests[-1].lat, ests[-1].lon, lat, lon) if ests and seen else None
        print(f"| {run} | " + (" | ".join(f"{got[k]:.1f}" for k in POINTS) if got else "no region") + " |", flush=True)
    if absent:  # the simulated rows stand; the real ones were not measured
        return skipped(f"{', '.join(absent)} absent: those real runs not measured")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

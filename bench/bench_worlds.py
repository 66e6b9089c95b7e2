"""ml on the scenario's own survey in every world family (services/simulator/worlds.py): how far off and how honest
its 95% region is when the channel is not the one the estimator assumes.

    OMP_NUM_THREADS=1 .venv/bin/python -m bench.bench_worlds [--scenario afar] [--seeds 30] [--worlds all]
        [--no-posterior-region]

Each seed is flown by the simulator (the scenario's lawnmower, no closed loop); the engine (ml, as live, its own
P0 and n) is given every target reading up to each mark (3 and 10 minutes of the flight) and the last estimate is
scored: error to the truth, and whether the truth lies inside its 95% region (error <= radius95_m). "none" is the
scenario's own channel.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")  # process start, before numpy loads

import numpy as np

from rssiloc.services.estimator.engine import EngineConfig, Estimator
from rssiloc.services.runtime.geo.frame import haversine_m
from rssiloc.services.simulator.api import simulate
from rssiloc.services.simulator.scenarios import build
from rssiloc.services.simulator.worlds import FAMILIES

MARKS_S = (180.0, 600.0)


def score(scenario: str, seed: int, world: str | None, posterior_region: bool = True
          ) -> dict[float, list[tuple[float, float, bool]]]:
    """Per mark (MARKS_S), per target: (error m, radius95 m, covered) of ml's estimate on its readings so far."""
    r = simulate(build(scenario, seed, world), seed)
    out: dict[float, list[tuple[float, float, bool]]] = {m: [] for m in MARKS_S}
    for tx in r.sim_truth.transmitters:
        rows_all = np.isfinite(r.scans.rssi_dbm[:, tx.channel])
        t_s = (r.scans.t_ns - r.sim_truth.t0_ns) / 1e9
        att = r.attitude_at_scans()
        for mark in MARKS_S:
            rows = rows_all & (t_s <= mark)
            eng = Estimator(EngineConfig(site="gcs", methods=("ml",), every=10**9, channels=frozenset({tx.channel}),
                                         posterior_region=posterior_region))
            eng.extend("1", tx.channel, r.scans.t_ns[rows], r.scans.lat[rows], r.scans.lon[rows],
                       r.scans.rel_alt_m[rows], r.scans.rssi_dbm[rows, tx.channel], att[rows])
            ests = eng.finish().estimates
            if not ests:
                out[mark].append((np.inf, np.inf, False))
                continue
            e = ests[-1]
            err = float(haversine_m(e.lat, e.lon, tx.lat, tx.lon))
            r95 = e.radius95_m if e.radius95_m is not None else np.inf
            out[mark].append((err, r95, err <= r95))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_worlds", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="afar")
    p.add_argument("--seeds", type=int, default=30)
    p.add_argument("--worlds", default="all", help=f"comma list of none, {', '.join(FAMILIES)} (default all)")
    p.add_argument("--no-posterior-region", dest="posterior_region", action="store_false",
                   help="score ml's local (sandwich) region instead of its posterior region")
    args = p.parse_args(argv)
    worlds = ["none", *FAMILIES] if args.worlds == "all" else args.worlds.split(",")
    bad = [w for w in worlds if w != "none" and w not in FAMILIES]
    if bad:
        p.error(f"unknown world family: {', '.join(bad)}")
    t0 = time.perf_counter()
    print(f"{args.scenario}, {args.seeds} seeds, ml on the scenario's own survey\n")
    print("| world | median err 3 min m | p90 3 min | median err 10 min m | p90 10 min | 95% coverage 3 / 10 min "
          "| median 95% radius 3 / 10 min m |")
    print("|---|---|---|---|---|---|---|")
    for w in worlds:
        scored = [score(args.scenario, s, None if w == "none" else w, args.posterior_region)
                  for s in range(args.seeds)]
        cols = [[row for sc in scored for row in sc[m]] for m in MARKS_S]  # per mark: every target's rows
        errs = [np.array([c[0] for c in col]) for col in cols]
        cover = [np.mean([c[2] for c in col]) for col in cols]
        radii = [np.median([c[1] for c in col]) for col in cols]
        print(f"| {w} | {np.median(errs[0]):.0f} | {np.quantile(errs[0], 0.9):.0f} | {np.median(errs[1]):.0f} | "
              f"{np.quantile(errs[1], 0.9):.0f} | {cover[0]:.2f} / {cover[1]:.2f} | {radii[0]:.0f} / {radii[1]:.0f} |",
              flush=True)
    print(f"\n{len(worlds) * args.seeds} flights in {time.perf_counter() - t0:.0f} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

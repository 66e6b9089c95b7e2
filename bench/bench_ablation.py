"""Where ml's distance to the Cramér-Rao bound comes from: the same flights re-simulated without the effects the
bound does not model, one at a time.

    .venv/bin/python -m bench.bench_ablation [--scenario gtu-flight] [--seeds 30]

Each seed's scenario is built once and flown four times with identical random streams (flight, GPS, shadowing,
fading): as it is; without its NLOS patches; without the receiver's antenna pattern; without either. ml runs on
every target with no calibration and with the attitude (the live configuration), and without the attitude on the
runs that keep the pattern. The bound is bench_accuracy's (bound_median_m: correlated shadowing + fading's white
part, P0 unknown), the same for all four: only the data change. Prints median error / median bound per variant.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")  # process start, before numpy loads

import numpy as np

from bench.bench_accuracy import bound_median_m
from rssiloc.services.estimator.ml import Readings, ml_estimate, weak_prior
from rssiloc.services.runtime.geo.frame import LocalFrame

VARIANTS = {"as simulated": (True, True), "no NLOS": (True, False), "no antenna pattern": (False, True),
            "neither": (False, False)}


def run(scenario: str, seed: int) -> list[dict[str, float | str]]:
    from rssiloc.services.simulator.api import simulate
    from rssiloc.services.simulator.scenarios import build

    rows: list[dict[str, float | str]] = []
    bounds: dict[int, float] = {}
    for name, (pattern, nlos) in VARIANTS.items():
        sc = build(scenario, seed)
        sc.links = [dataclasses.replace(link, antenna_pattern=link.antenna_pattern and pattern,
                                        nlos_patches=link.nlos_patches if nlos else ()) for link in sc.links]
        sim = simulate(sc, seed)
        scans, truth = sim.scans, sim.truth
        frame = LocalFrame(truth["home"]["lat"], truth["home"]["lon"])
        x, y = frame.to_local(scans.lat, scans.lon)
        att = sim.attitude_at_scans()
        for tx in truth["transmitters"]:
            ch = tx["channel"]
            ok = np.isfinite(scans.rssi_dbm[:, ch])
            tx_x, tx_y = (float(v[0]) for v in frame.to_local([tx["lat"]], [tx["lon"]]))
            dz = scans.rel_alt_m[ok] - tx["height_m"]
            if ch not in bounds:
                bounds[ch] = bound_median_m(x[ok], y[ok], dz, tx_x, tx_y, tx)
            for with_att in (True, False) if pattern else (True,):
                rd = Readings(x[ok], y[ok], dz, scans.rssi_dbm[ok, ch], attitude_rad=att[ok] if with_att else None,
                              sample_interval_s=1.0)
                sol = ml_estimate(rd, weak_prior())
                label = name if with_att else f"{name}, ml without attitude"
                rows.append({"variant": label, "err": float(np.hypot(sol.x - tx_x, sol.y - tx_y)),
                             "bound": bounds[ch]})
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_ablation", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="gtu-flight")
    p.add_argument("--seeds", type=int, default=30)
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    rows = [r for seed in range(args.seeds) for r in run(args.scenario, seed)]
    cmd = "python -m bench.bench_ablation " + " ".join(argv if argv is not None else sys.argv[1:])
    print(f"command: {cmd.strip()}  ({time.perf_counter() - t0:.0f} s)")
    print(f"| {args.scenario} | runs | ml median m | bound median m | median / bound |")
    print("|---|---|---|---|---|")
    for label in dict.fromkeys(str(r["variant"]) for r in rows):
        err = [float(r["err"]) for r in rows if r["variant"] == label]
        bnd = [float(r["bound"]) for r in rows if r["variant"] == label]
        print(f"| {label} | {len(err)} | {np.median(err):.1f} | {np.median(bnd):.1f} | "
              f"{np.median(err) / np.median(bnd):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

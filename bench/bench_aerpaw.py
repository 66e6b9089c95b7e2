"""The four AERPAW AFAR digital-twin runs and the real testbed flight: `rssiloc estimate`'s engine on the raw 30 Hz
logs, no per-run tuning.

    .venv/bin/python -m bench.bench_aerpaw [--data ../shared/data/afar-digital-twin] [--real ../shared/data/afar-real]
        [--methods ml,svd,paper]

Power is uncalibrated (an unknown dB offset), so there is no calibration: ml fits P0 and n itself; svd and paper
get the offline self-calibration (as `rssiloc estimate` does). The transmitter is on the ground (height 0), the
take-off and landing minutes are in the logs. Published anchor on the real testbed: 18.2 m mean (RealAdaptRNet).
ml's 95% region (the posterior under correlated shadowing, ml/region.py): its radius about the point, its area,
its pieces and whether it holds the truth. Without the digital-twin directory it says so and exits bench.SKIPPED
(3); the real flight's row is left out (and says so) when its directory is absent.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # process start, before numpy/sklearn load

import numpy as np

from bench import skipped
from rssiloc.services.estimator.engine import EngineConfig
from rssiloc.services.estimator.paper import PaperParams
from rssiloc.services.offline.estimate import estimate_file
from rssiloc.services.runtime.geo.frame import haversine_m

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "afar-digital-twin"
TRUTH = {  # from the data's README
    "2023-11-16_15-36-03": (35.7291326, -78.6970441),
    "run51": (35.7301693, -78.6970517),
    "run52": (35.7283338, -78.6979427),
    "run53": (35.7291326, -78.6970441),
}
REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "afar-real"
REAL_TRUTH = {"2023-12-04_14-57-49": (35.72806709, -78.69730398)}  # the rover's surveyed spot (the data's README)
EVERY = 50  # as live; the last complete iteration is the result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_aerpaw", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=DATA)
    p.add_argument("--real", type=Path, default=REAL, help="the real testbed flight's directory")
    p.add_argument("--methods", default="ml,svd,paper")
    args = p.parse_args(argv)
    if not args.data.is_dir():
        return skipped(f"{args.data} is absent: nothing to measure")
    methods = tuple(args.methods.split(","))
    errs: dict[str, list[float]] = {m: [] for m in methods}
    print(f"| run | {' | '.join(m + ' err m' for m in methods)} | ml r95 m | ml region m^2, pieces | truth inside "
          "| ml P0 dB, n |")
    print("|---|" + "---|" * (len(methods) + 4))
    runs = [(args.data / f"{run}.csv", run, truth) for run, truth in TRUTH.items()]
    if args.real.is_dir():
        runs += [(args.real / f"{run}.csv", f"{run} (REAL)", truth) for run, truth in REAL_TRUTH.items()]
    else:
        print(f"(the real flight is left out: {args.real} is absent)")
    for path, run, (tlat, tlon) in runs:
        if not path.exists():
            print(f"| {run} | missing |")
            continue
        t0 = time.perf_counter()
        cfg = EngineConfig(site="offline", methods=methods, every=EVERY, paper=PaperParams(m_a=50.0, every=EVERY))
        ests, _rej = estimate_file(path, cfg)
        by = {e.method: e for e in ests}
        row = []
        for m in methods:
            e = by.get(m)
            err = float(haversine_m(e.lat, e.lon, tlat, tlon)) if e else float("inf")
            errs[m].append(err)
            row.append(f"{err:.1f}")
        ml = by.get("ml")
        extra = "- | - | - | -"
        if ml and ml.radius95_m is not None:
            err_ml = float(haversine_m(ml.lat, ml.lon, tlat, tlon))
            area = f"{ml.region_area_m2:,.0f}, {ml.region_pieces}" if ml.region_area_m2 is not None else "-"
            extra = (f"{ml.radius95_m:.1f} | {area} | {'yes' if err_ml <= ml.radius95_m else 'no'} | "
                     f"{ml.p0_dbm:.1f}, {ml.n:.2f}")
        print(f"| {run} | {' | '.join(row)} | {extra} |  ({time.perf_counter() - t0:.0f} s)")
    for m in methods:
        v = np.array(errs[m])
        print(f"{m}: median {np.median(v):.1f} m, mean {np.mean(v):.1f} m over {v.size} runs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

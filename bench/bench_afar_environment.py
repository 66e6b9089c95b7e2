"""The radio environment of the four AERPAW AFAR runs, measured: what the `afar-twin` scenario is built from.

    .venv/bin/python -m bench.bench_afar_environment [--data ../shared/data/afar-digital-twin]

Per run (airborne rows only, alt_m > 20 m; the 30 Hz power averaged per second, as positions update at ~3 Hz): the
least-squares log-distance fit at the TRUE transmitter position (P0 at 100 m, n, on the slant range to a ground
transmitter), the residuals' standard deviation, and an exponential variogram gamma(h) = nugget + s^2 (1 - exp(-h /
D)) fitted to the residuals' binned semivariance over horizontal separation h (scipy curve_fit): s is the
shadowing's standard deviation, D its correlation distance. Exits bench.SKIPPED (3) when the data is absent.
"""

from __future__ import annotations

import argparse
import itertools
import math
from pathlib import Path

import numpy as np
import numpy.typing as npt
from scipy.optimize import curve_fit

from bench import skipped
from rssiloc.services.runtime.geo.frame import LocalFrame

Array = npt.NDArray[np.float64]
DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "afar-digital-twin"
TRUTH = {  # ../shared/data/README.md
    "2023-11-16_15-36-03": (35.7291326, -78.6970441),
    "run51": (35.7301693, -78.6970517),
    "run52": (35.7283338, -78.6979427),
    "run53": (35.7291326, -78.6970441),
}
MIN_ALT_M = 20.0
BINS_M = np.array([0.0, 5.0, 10.0, 20.0, 30.0, 45.0, 60.0, 80.0, 100.0, 130.0, 160.0])
PAIRS = 1500  # residuals sampled for the variogram (pairs: PAIRS^2 / 2)


def per_second(path: Path, truth: tuple[float, float]) -> tuple[Array, Array, Array, Array]:
    """x, y (m from the transmitter), height above take-off (m) and power (dB), one row per airborne second."""
    a = np.genfromtxt(path, delimiter=",", names=True)
    a = a[a["alt_m"] > MIN_ALT_M]
    x, y = LocalFrame(*truth).to_local(a["lat"], a["lon"])
    _u, inv = np.unique(np.floor(a["time_s"]), return_inverse=True)
    count = np.bincount(inv)

    def mean(v: Array) -> Array:
        return np.asarray(np.bincount(inv, v) / count, dtype=float)

    return mean(x), mean(y), mean(a["alt_m"]), mean(a["rssi_dbm"])


def _expo(h: Array, nugget: float, sill: float, corr_m: float) -> Array:
    return np.asarray(nugget + sill * (1.0 - np.exp(-h / corr_m)), dtype=float)


def measure(x: Array, y: Array, h: Array, r: Array) -> dict[str, float]:
    """The fit at the truth and the variogram's parameters (see the module docstring)."""
    ell = 10.0 * np.log10(np.sqrt(x * x + y * y + h * h) / 100.0)
    a = np.column_stack([np.ones_like(ell), -ell])
    (p0, n), *_ = np.linalg.lstsq(a, r, rcond=None)
    e = r - a @ np.array([p0, n])
    pick = np.random.default_rng(0).choice(x.size, min(x.size, PAIRS), replace=False)
    dist = np.hypot(x[pick, None] - x[None, pick], y[pick, None] - y[None, pick])
    semi = 0.5 * (e[pick, None] - e[None, pick]) ** 2
    mids, gam = [], []
    for lo, hi in itertools.pairwise(BINS_M):
        k = (dist > lo) & (dist <= hi)
        if k.sum() > 20:
            mids.append(float(dist[k].mean()))
            gam.append(float(semi[k].mean()))
    (nug, sill, corr), _cov = curve_fit(_expo, np.array(mids), np.array(gam), p0=(0.1, float(e.var()), 30.0),
                                        bounds=([0.0, 1e-3, 1.0], [np.inf, np.inf, 500.0]))
    return {"p0_dbm": float(p0), "n": float(n), "resid_sd_db": float(e.std()), "nugget_db": math.sqrt(nug),
            "sigma_db": math.sqrt(sill), "corr_m": float(corr), "min_range_m": float(np.hypot(x, y).min()),
            "seconds": float(x.size)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_afar_environment", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=DATA)
    args = p.parse_args(argv)
    if not args.data.is_dir():
        return skipped(f"{args.data} is absent (the AERPAW AFAR runs live in ../shared/data)")
    rows = {run: measure(*per_second(args.data / f"{run}.csv", tr)) for run, tr in TRUTH.items()
            if (args.data / f"{run}.csv").is_file()}
    print("| run | airborne s | closest m | P0 @100 m dB | n | residual sd dB | shadowing sigma dB | "
          "correlation m | nugget dB |")
    print("|---" * 9 + "|")
    for run, m in rows.items():
        print(f"| {run} | {m['seconds']:.0f} | {m['min_range_m']:.0f} | {m['p0_dbm']:.1f} | {m['n']:.2f} | "
              f"{m['resid_sd_db']:.2f} | {m['sigma_db']:.2f} | {m['corr_m']:.0f} | {m['nugget_db']:.2f} |")
    for key in ("n", "sigma_db", "corr_m"):
        print(f"median {key}: {np.median([m[key] for m in rows.values()]):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Reproduce the seed paper's results on the simulator: Table I (SVD vs the paper's method), the m_a sweep (its
Fig. 5) and the error per iteration (its Fig. 6). Tables on stdout, PNGs in --out (default out/paper/).

    .venv/bin/python -m bench.bench_paper_table [--seeds 20] [--out DIR] [--quick]

Errors are haversine metres between estimate and truth over every target of every seed; calibration either
"loiter" (the paper's: P0 and n fitted on the beacon during the first loiter) or "truth" (each transmitter's own
simulated P0, d0, n: isolates the localisation method from the calibration).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

os.environ.setdefault("OMP_NUM_THREADS", "1")  # process start, before numpy/sklearn load: no oversubscription

import numpy as np

from rssiloc.schemas.messages import Calibration, RssiSample
from rssiloc.services.estimator.engine import Beacon, EngineConfig, Estimator
from rssiloc.services.estimator.paper import PaperParams
from rssiloc.services.runtime.geo.frame import LocalFrame, haversine_m

if TYPE_CHECKING:
    from rssiloc.services.simulator.api import Scans

SCENARIOS = {"gtu-sim": 130.0, "gtu-flight": 50.0, "konya": 50.0}  # the paper's m_a per kind of data
PAPER_TABLE = {"gtu-sim": (23, 7), "gtu-flight": (157, 43), "konya": (435, 145)}  # its Table I: SVD, ours (m)
METHODS = ("svd", "paper", "paper-rms")


def samples_of(scans: Scans, vehicle: str = "v1") -> list[RssiSample]:
    out = []
    for i in range(scans.t_ns.size):
        for ch in np.flatnonzero(np.isfinite(scans.rssi_dbm[i])):
            out.append(RssiSample(int(scans.t_ns[i]), vehicle, int(ch), float(scans.lat[i]), float(scans.lon[i]),
                                  float(scans.alt_m[i]), float(scans.rel_alt_m[i]), float(scans.rssi_dbm[i, ch])))
    return out


def run(scenario: str, seed: int, m_a: float, calibration: str, methods: tuple[str, ...] = METHODS,
        ) -> tuple[dict[tuple[int, str], float], Estimator, dict[str, Any]]:
    """Errors (m) per (channel, method) of one simulated flight, the engine (for its iterations), the truth."""
    from rssiloc.services.simulator.api import simulate

    sim = simulate(scenario, seed)
    truth = sim.truth
    b = truth["beacon"]
    cfg = EngineConfig(methods=methods, beacon=Beacon(b["channel"], b["lat"], b["lon"], b["height_m"]),
                       paper=PaperParams(m_a=m_a), tx_height_m=float(truth["transmitters"][0]["height_m"]))
    eng = Estimator(cfg)
    if calibration == "truth":
        for tx in truth["transmitters"]:
            eng.on_calibration(Calibration(0, "v1", tx["channel"], tx["p0_dbm"], tx["d0_m"], tx["n"],
                                           tx["sigma_db"], 0, "truth"))
    last = {}
    for s in samples_of(sim.scans):
        for est in eng.on_sample(s).estimates:
            last[(est.channel, est.method)] = est
    errs = {}
    for tx in truth["transmitters"]:
        for m in methods:
            e = last.get((tx["channel"], m))
            errs[(tx["channel"], m)] = float(haversine_m(e.lat, e.lon, tx["lat"], tx["lon"])) if e else float("inf")
    return errs, eng, truth


def stats(v: list[float]) -> str:
    """Median and 90th percentile; a target with no estimate counts as an infinite error (shown as inf)."""
    a = np.sort(np.array(v))
    q = lambda p: a[min(int(np.ceil(p * a.size)) - 1, a.size - 1)]  # noqa: E731  (order statistic: inf-safe)
    return f"{q(0.5):8.0f} {q(0.9):8.0f}"


def table(seeds: int) -> None:
    print(f"Table I, {seeds} seeds: median and 90th percentile of the error (m), all targets; paper's numbers right")
    print(f"{'scenario':<11} {'calib':<7}" + "".join(f" {m + ' med':>10} {'p90':>7}" for m in METHODS)
          + "   paper: SVD ours")
    for sc, m_a in SCENARIOS.items():
        for cal in ("loiter", "truth"):
            acc: dict[str, list[float]] = {m: [] for m in METHODS}
            t0 = time.perf_counter()
            for seed in range(seeds):
                errs, _eng, _t = run(sc, seed, m_a, cal)
                for (_ch, m), err in errs.items():
                    acc[m].append(err)
            svd_p, ours_p = PAPER_TABLE[sc]
            print(f"{sc:<11} {cal:<7}" + "".join(f" {stats(acc[m])}" for m in METHODS)
                  + f"   {svd_p:>5} {ours_p:>4}   ({time.perf_counter() - t0:.0f} s)")
            sys.stdout.flush()


def sweep(seeds: int, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = list(range(50, 191, 20))
    print(f"m_a sweep on gtu-sim, truth calibration, {seeds} seeds: median error (m) of paper / paper-rms / svd")
    med = {m: [] for m in METHODS}  # type: dict[str, list[float]]
    for m_a in values:
        acc: dict[str, list[float]] = {m: [] for m in METHODS}
        for seed in range(seeds):
            errs, _e, _t = run("gtu-sim", seed, float(m_a), "truth")
            for (_ch, m), err in errs.items():
                acc[m].append(err)
        for m in METHODS:
            med[m].append(float(np.median(acc[m])))
        print(f"  m_a {m_a:>3}: " + "  ".join(f"{m} {med[m][-1]:6.0f}" for m in METHODS))
    fig, ax = plt.subplots(figsize=(6, 4))
    for m in METHODS:
        ax.plot(values, med[m], marker="o", label=m)
    ax.set(xlabel="m_a (m)", ylabel="median error (m)", title=f"gtu-sim, {seeds} seeds (cf. the paper's Fig. 5)")
    ax.legend()
    fig.savefig(out / "ma_sweep.png", dpi=120, bbox_inches="tight")
    plt.close(fig)


def per_iteration(out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _errs, eng, truth = run("gtu-sim", 0, 130.0, "truth", methods=("paper",))
    tx = truth["transmitters"][0]
    ch = next(c for (v, c) in eng.channels if c == tx["channel"] and v == "v1")
    st = eng.channels[("v1", ch)]
    frame = st.track.frame
    assert isinstance(frame, LocalFrame)
    its = st.papers["paper"].iterations
    lat, lon = frame.to_geodetic([i.x for i in its], [i.y for i in its])
    pos_err = haversine_m(lat, lon, tx["lat"], tx["lon"])
    it_err = np.array([i.error for i in its])
    best_err, best = [], None
    track = replace(st.papers["paper"].params)
    for k, i in enumerate(its):
        ok = i.n_nodes >= track.min_nodes
        if best is None or (ok and (its[best].n_nodes < track.min_nodes or i.error < its[best].error)):
            best = k
        best_err.append(pos_err[best])
    print("error per iteration, gtu-sim seed 0, channel", ch, "(iteration: nodes, iteration error m^2, position "
          "error m, best-so-far error m)")
    for k, i in enumerate(its):
        print(f"  {i.iteration:>3}: {i.n_nodes:>3} {i.error:12.4g} {pos_err[k]:8.0f} {best_err[k]:8.0f}")
    fig, ax1 = plt.subplots(figsize=(7, 4))
    ax1.plot([i.iteration for i in its], pos_err, "o-", label="position error of the iteration (m)")
    ax1.plot([i.iteration for i in its], best_err, "s-", label="estimate = min-error iteration so far (m)")
    ax1.set(xlabel="iteration (50 samples each)", ylabel="error (m)", title="gtu-sim seed 0 (cf. the paper's Fig. 6)")
    ax2 = ax1.twinx()
    ax2.semilogy([i.iteration for i in its], it_err, "k:", label="iteration error ||Ax-b|| (m^2)")
    ax2.set_ylabel("iteration error (m^2)")
    ax1.legend(loc="upper right", fontsize=8)
    fig.savefig(out / "per_iteration.png", dpi=120, bbox_inches="tight")
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_paper_table", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--out", type=Path, default=Path("out/paper"))
    p.add_argument("--quick", action="store_true", help="3 seeds, for a smoke run")
    args = p.parse_args(argv)
    try:
        import rssiloc.services.simulator.api  # noqa: F401
    except ImportError:
        print("rssiloc.services.simulator.api is not available: nothing to reproduce")
        return 0
    seeds = 3 if args.quick else args.seeds
    args.out.mkdir(parents=True, exist_ok=True)
    table(seeds)
    sweep(min(seeds, 10), args.out)
    per_iteration(args.out)
    print(f"plots in {args.out}/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

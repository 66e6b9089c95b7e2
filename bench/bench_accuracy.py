"""Accuracy of every method on the simulator, against the Cramér-Rao bound, with the coverage of ml's 95% region.

    .venv/bin/python -m bench.bench_accuracy [--seeds 70] [--paper-seeds 10] [--no-attitude]
                                             [--scenarios gtu-sim,gtu-flight,konya,line] [--hover-seeds 30]

Per scenario and seed, every target: ml fitted on all the flight's samples with NO calibration (P0 and n fitted: the
self-calibrating case, the hardest), with the aircraft's attitude at each scan as ingest attaches it (the receive
dipole's pattern; --no-attitude: the elevation-only term, as for a source without ATTITUDE); svd and paper through
the engine with the paper's first-loiter calibration (as bench_paper_table, on the first --paper-seeds seeds: they
are ~20x slower). The bound: log-normal shadowing with the scenario's sigma and exp(-d/D) correlation plus the white
part of the max-of-10 fading, P0 unknown, n known (so ml, which also fits n, is compared with a bound that is easier
than its problem); over the airborne samples (what ml uses). NLOS patches and the antenna pattern are outside the
bound's model.
Ratio = median error / median of the bound's 50% radius. Coverage: fraction of runs whose truth is inside the 95%
ellipse of the reported covariance, and inside the reported 95% circle (radius95_m). `line` is the straight-line
flight (every leg on one line: a target and its mirror across it read alike): its rows measure how often ml flags
the solution `ambiguous` and whether the widened region (both candidates) holds the truth; it is left out of the
overall coverage figure, which calibrates COVERAGE_INFLATION on the survey scenarios.

--hover-seeds N (issue 15's hover trap): ml on N seeds of `afar` (a multirotor's 30 m lawnmower, flown on), of
`afar-hover` (the same lawnmower, then hovering at its last point for the rest of the 10 minutes) and of afar-hover
cut where the hover begins (what the flight knew before it hovered), each with readings at one place merged
(ml/dedup.merge_places, now) and with exact repeats merged only (the rule before): median, p90 and mean error and
the 95% circle's coverage. The hover's readings share one shadowing value: they must not make the estimate worse
than the flight without them.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")  # process start, before numpy/sklearn load

import numpy as np

from rssiloc.services.estimator.crlb import (
    ReadingErrors,
    bound_median_error_m,
    fading_max_std_db,
    fisher_information,
    position_bound,
)
from rssiloc.services.estimator.ml import FitOptions, Readings, ml_estimate, weak_prior
from rssiloc.services.estimator.ml.dedup import SAME_POSITION_M
from rssiloc.services.estimator.ml.segments import airborne_mask
from rssiloc.services.estimator.ml.uncertainty import inside_ellipse
from rssiloc.services.runtime.geo.frame import LocalFrame

SCENARIOS = ("gtu-sim", "gtu-flight", "konya", "line")
M_A = {"gtu-sim": 130.0, "gtu-flight": 50.0, "konya": 50.0, "line": 130.0}
AMBIGUITY_SCENARIOS = ("line",)  # not in the overall coverage: a region that holds two candidates is wide by design


def hover_start(x: np.ndarray, y: np.ndarray, radius_m: float = 10.0) -> int:
    """The first scan from which the aircraft stays within radius_m of where it ends (x, y (N,) m): the hover."""
    away = np.flatnonzero(np.hypot(x - x[-1], y - y[-1]) > radius_m)
    return int(away[-1]) + 1 if away.size else 0


def ml_runs(scenario: str, seed: int, attitude: bool = True, place_m: float | None = None,
            cut_hover: bool = False) -> list[dict[str, float]]:
    """ml on every target of a simulated flight; place_m: ml's place cell (None: its own rule); cut_hover: only
    the scans before the final hover."""
    from rssiloc.services.simulator.api import simulate

    sim = simulate(scenario, seed)
    sc, truth = sim.scans, sim.truth
    att = sim.attitude_at_scans()
    frame = LocalFrame(truth["home"]["lat"], truth["home"]["lon"])
    x, y = frame.to_local(sc.lat, sc.lon)
    before = np.arange(x.size) < (hover_start(x, y) if cut_hover else x.size)
    out = []
    for tx in truth["transmitters"]:
        ch = tx["channel"]
        ok = np.isfinite(sc.rssi_dbm[:, ch]) & before
        tx_x, tx_y = frame.to_local([tx["lat"]], [tx["lon"]])
        dz = sc.rel_alt_m[ok] - tx["height_m"]
        t0 = time.perf_counter()
        dt = np.diff(sc.t_ns[ok]) / 1e9  # as the live engine: the latency search only where it can matter
        rd = Readings(x[ok], y[ok], dz, sc.rssi_dbm[ok, ch], attitude_rad=att[ok] if attitude else None,
                      sample_interval_s=float(np.median(dt)))
        sol = ml_estimate(rd, weak_prior(), FitOptions(place_m=place_m))
        ms = (time.perf_counter() - t0) * 1e3
        err = np.array([sol.x - tx_x[0], sol.y - tx_y[0]])
        out.append({"err": float(np.hypot(*err)), "in_ellipse": float(inside_ellipse(err, sol.cov_xy)),
                    "in_circle": float(np.hypot(*err) <= sol.radius95_m), "r95": sol.radius95_m,
                    "crlb_med": bound_median_m(x[ok], y[ok], dz, float(tx_x[0]), float(tx_y[0]), tx), "ms": ms,
                    "n_fit": sol.n, "n_true": tx["n"], "ambiguous": float(sol.ambiguous),
                    "mirror_err": (float(np.hypot(sol.mirror_x - tx_x[0], sol.mirror_y - tx_y[0]))
                                   if sol.mirror_x is not None and sol.mirror_y is not None else float("nan"))})
    return out


def bound_median_m(x: np.ndarray, y: np.ndarray, dz: np.ndarray, tx_x: float, tx_y: float,
                   tx: dict[str, float]) -> float:
    """The bound's median radial error (m) for one transmitter (its truth dict `tx`, local position tx_x, tx_y)
    over the airborne ones of the samples x, y, dz (N,) m: the bench's yardstick, shared with bench_ablation."""
    air = airborne_mask(dz)
    white = float(np.hypot(fading_max_std_db(tx["k_factor"]), 0.5 / np.sqrt(12)))  # + 0.5 dB quantisation
    errors = ReadingErrors(tx["sigma_db"], tx["shadowing_corr_m"], white)
    fim = fisher_information(x[air], y[air], dz[air], (tx_x, tx_y), tx["n"], tx["d0_m"], errors)
    return bound_median_error_m(position_bound(fim))


def engine_runs(scenario: str, seed: int) -> dict[str, list[float]]:
    from bench.bench_paper_table import run

    errs, _eng, _t = run(scenario, seed, M_A.get(scenario, 50.0), "loiter", methods=("svd", "paper"))
    out: dict[str, list[float]] = {"svd": [], "paper": []}
    for (_ch, m), e in errs.items():
        out[m].append(e)
    return out


def hover_trap(seeds: int) -> None:
    """The hover-trap table (see the module docstring), with each flight's error change per seed against afar
    (the lawnmower flown on) and against the hover's own flight cut where the hover begins."""
    print(f"hover trap, {seeds} seeds (seeds 0..{seeds - 1}), ml with attitude; change = per-seed error minus the "
          "reference's, median / mean m:")
    print("| flight | ml's readings at one place | runs | median m | p90 m | mean m | cover 95% circle "
          "| change vs afar | change vs cut |")
    print("|---|---|---|---|---|---|---|---|---|")
    flights = (("afar: the lawnmower flown on", "afar", False),
               ("afar-hover: then a hover for the rest", "afar-hover", False),
               ("afar-hover cut where the hover begins", "afar-hover", True))
    for rule, place in (("merged (now)", None), ("exact repeats only (before)", SAME_POSITION_M)):
        runs = {name: [r for seed in range(seeds) for r in ml_runs(scen, seed, place_m=place, cut_hover=cut)]
                for name, scen, cut in flights}
        err = {name: np.array([r["err"] for r in rs]) for name, rs in runs.items()}
        law, cut_e = err[flights[0][0]], err[flights[2][0]]
        for name, rs in runs.items():
            e = err[name]
            print(f"| {name} | {rule} | {e.size} | {q(list(e), 0.5):.1f} | {q(list(e), 0.9):.1f} | {e.mean():.1f} | "
                  f"{np.mean([r['in_circle'] for r in rs]):.2f} | {np.median(e - law):+.1f} / {np.mean(e - law):+.1f} "
                  f"| {np.median(e - cut_e):+.1f} / {np.mean(e - cut_e):+.1f} |", flush=True)


def q(v: list[float], p: float) -> float:
    a = np.sort(np.asarray(v, dtype=float))
    return float(a[min(int(np.ceil(p * a.size)) - 1, a.size - 1)]) if a.size else float("nan")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_accuracy", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=70, help="ml + bound seeds per scenario (default 70: >= 200 runs)")
    p.add_argument("--paper-seeds", type=int, default=10, help="svd/paper seeds per scenario (default 10)")
    p.add_argument("--scenarios", default=",".join(SCENARIOS))
    p.add_argument("--no-attitude", action="store_true", help="ml without the attitude (elevation-only pattern)")
    p.add_argument("--hover-seeds", type=int, default=0, help="also the hover-trap table on N seeds (default 0)")
    args = p.parse_args(argv)
    try:
        import rssiloc.services.simulator.api  # noqa: F401
    except ImportError:
        print("rssiloc.services.simulator.api is not available: nothing to measure")
        return 0
    cmd = "python -m bench.bench_accuracy " + " ".join(argv if argv is not None else sys.argv[1:])
    if args.hover_seeds:
        hover_trap(args.hover_seeds)
    rows = []
    total_in_e, total_in_c, total_n = 0.0, 0.0, 0
    for scen in (s for s in args.scenarios.split(",") if s):
        t0 = time.perf_counter()
        ml = [r for seed in range(args.seeds) for r in ml_runs(scen, seed, not args.no_attitude)]
        eng: dict[str, list[float]] = {"svd": [], "paper": []}
        for seed in range(args.paper_seeds):
            for m, v in engine_runs(scen, seed).items():
                eng[m].extend(v)
        crlb_med = float(np.median([r["crlb_med"] for r in ml]))
        errs = [r["err"] for r in ml]
        cov_e = float(np.mean([r["in_ellipse"] for r in ml]))
        cov_c = float(np.mean([r["in_circle"] for r in ml]))
        amb = float(np.mean([r["ambiguous"] for r in ml]))
        if scen not in AMBIGUITY_SCENARIOS:
            total_in_e += sum(r["in_ellipse"] for r in ml)
            total_in_c += sum(r["in_circle"] for r in ml)
            total_n += len(ml)
        else:
            mirror_best = [min(r["err"], r["mirror_err"]) for r in ml if r["ambiguous"]]
            print(f"# {scen}: ambiguous {amb:.3f} of {len(ml)} runs; median error of the nearer candidate when "
                  f"ambiguous {q(mirror_best, 0.5):.0f} m; median error of the reported point "
                  f"{q(errs, 0.5):.0f} m", file=sys.stderr)
        rows.append((scen, "ml", len(ml), q(errs, 0.5), q(errs, 0.9), crlb_med, f"{cov_e:.3f}", f"{cov_c:.3f}",
                     f"{amb:.3f}"))
        for m in ("svd", "paper"):
            rows.append((scen, m, len(eng[m]), q(eng[m], 0.5), q(eng[m], 0.9), crlb_med, "-", "-", "-"))
        print(f"# {scen}: {len(ml)} ml runs, median ml compute {np.median([r['ms'] for r in ml]):.0f} ms, "
              f"median r95 {np.median([r['r95'] for r in ml]):.0f} m, median |n_fit - n| "
              f"{np.median([abs(r['n_fit'] - r['n_true']) for r in ml]):.2f}, "
              f"bound median {crlb_med:.1f} m ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    print(f"command: {cmd.strip()}")
    print("| scenario | method | runs | median m | p90 m | CRLB median m | median / CRLB | cover 95% ellipse "
          "| cover 95% circle | ambiguous |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for scen, m, n, med, p90, cr, ce, cc, am in rows:
        print(f"| {scen} | {m} | {n} | {med:.1f} | {p90:.1f} | {cr:.1f} | {med / cr:.2f} | {ce} | {cc} | {am} |")
    if total_n:
        print(f"ml coverage over all {total_n} survey runs (not {', '.join(AMBIGUITY_SCENARIOS)}): ellipse "
              f"{total_in_e / total_n:.3f}, circle {total_in_c / total_n:.3f} (target 0.93-0.97)")
    ml_vs_paper = {r[0]: r[3] for r in rows if r[1] == "paper"}
    for r in rows:
        if r[1] == "ml" and ml_vs_paper.get(r[0], 0) > 0:
            print(f"{r[0]}: paper median / ml median = {ml_vs_paper[r[0]] / r[3]:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The planner's question, timed: expected_information for C candidate paths x K readings each (default 100 x 20),
one thread. Prints p50/p99 ms per call over --calls calls, for independent and correlated shadowing, with and
without the elevation pattern term (p = 4 / 5). Prints figures; never passes or fails on time.

    OMP_NUM_THREADS=1 .venv/bin/python -m bench.bench_information [--candidates 100] [--readings 20] [--calls 500]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # process start, before numpy loads: one thread, as measured
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import time

import numpy as np

from rssiloc.services.runtime.information import Solution, expected_information, prior_information


def candidates(c: int, k: int, seed: int = 0) -> np.ndarray:
    """C random-walk paths of K readings (20-60 m steps, 60-150 m up) within 1.5 km of the transmitter."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(-1500.0, 1500.0, (c, 1, 2))
    ang = rng.uniform(0.0, 2.0 * np.pi, (c, k))
    step = rng.uniform(20.0, 60.0, (c, k))
    xy = start + np.cumsum(np.stack((step * np.cos(ang), step * np.sin(ang)), axis=-1), axis=1)
    return np.concatenate((xy, rng.uniform(60.0, 150.0, (c, 1, 1)) * np.ones((c, k, 1))), axis=-1)


def time_calls(cand: np.ndarray, sol: Solution, pinfo: np.ndarray, calls: int) -> np.ndarray:
    expected_information(cand, sol, pinfo)  # warm: first-call imports and allocations
    ms = np.empty(calls)
    for i in range(calls):
        t0 = time.perf_counter()
        expected_information(cand, sol, pinfo)
        ms[i] = (time.perf_counter() - t0) * 1e3
    return ms


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--candidates", type=int, default=100)
    ap.add_argument("--readings", type=int, default=20)
    ap.add_argument("--calls", type=int, default=500)
    a = ap.parse_args(argv)
    print(f"$ OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']} python -m bench.bench_information "
          f"--candidates {a.candidates} --readings {a.readings} --calls {a.calls}")
    cand = candidates(a.candidates, a.readings)
    cov = np.array([[900.0, 150.0], [150.0, 400.0]])
    print(f"expected_information, C = {a.candidates} candidates x K = {a.readings} readings, one thread:")
    for corr in (0.0, 60.0):
        for tilt_sd in (None, 1.0):
            sol = Solution(30.0, -40.0, -40.0, 2.2, 4.0, corr_m=corr)
            pinfo = prior_information(cov, 3.0, 0.3, tilt_sd)
            ms = time_calls(cand, sol, pinfo, a.calls)
            label = f"corr_m {corr:4.0f}, p = {pinfo.shape[0]}"
            print(f"  {label}: p50 {np.percentile(ms, 50):.2f} ms, p99 {np.percentile(ms, 99):.2f} ms "
                  f"({1e3 * np.percentile(ms, 50) / a.candidates:.1f} us per candidate)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

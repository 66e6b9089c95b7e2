"""Estimator benchmarks: per-update latency at N = 3,600 samples (p50/p99 per method) and the paper's method over a
whole N = 18,000-sample flight (wall time and peak memory). Prints figures; never passes or fails on time.

    .venv/bin/python -m bench.bench_estimator
"""

from __future__ import annotations

import os
import resource
import time
import tracemalloc

os.environ.setdefault("OMP_NUM_THREADS", "1")  # process start, before numpy/sklearn load: no oversubscription

import numpy as np

from rssiloc.services.estimator.engine import EngineConfig, Estimator, FixedCalibration
from tests.support.synthetic import flight

TX = (40.806, 29.359)


def latency(method: str, n: int = 3600, updates: int = 60, attitude: bool = False) -> np.ndarray:
    """ms per update at n samples: the engine fed to n, then `updates` more iterations timed (each 50 samples);
    `attitude`: the samples carry an attitude (ml then models the receive dipole's pattern)."""
    total = n + 50 * updates
    f = flight(*TX, n=total, sigma_db=4.0, seed=1, side_m=2500.0)
    samples = f.samples(attitude=attitude)
    eng = Estimator(EngineConfig(methods=(method,), fixed=FixedCalibration(-40, 100, 2.0)))
    for s in samples[:n]:
        eng.on_sample(s)
    times = []
    for s in samples[n:]:
        t0 = time.perf_counter()
        out = eng.on_sample(s)
        dt = (time.perf_counter() - t0) * 1e3
        if out.estimates:
            times.append(dt)
    return np.array(times)


def whole_flight(method: str, n: int = 18_000) -> tuple[float, float, float, int]:
    """(seconds, Python-heap peak MB, process max RSS MB, estimates) for a whole n-sample flight; the heap peak
    comes from a second pass under tracemalloc (which slows allocation, so it is not timed)."""
    f = flight(*TX, n=n, sigma_db=4.0, seed=2, side_m=4000.0)
    samples = f.samples()
    eng = Estimator(EngineConfig(methods=(method,), fixed=FixedCalibration(-40, 100, 2.0)))
    t0 = time.perf_counter()
    count = 0
    for s in samples:
        count += len(eng.on_sample(s).estimates)
    secs = time.perf_counter() - t0
    eng = Estimator(EngineConfig(methods=(method,), fixed=FixedCalibration(-40, 100, 2.0)))
    tracemalloc.start()
    for s in samples:
        eng.on_sample(s)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return secs, peak / 2**20, rss, count


def main() -> None:
    # the whole flight first, so the process's max RSS is the paper method's own
    secs, peak, rss, count = whole_flight("paper")
    print(f"paper over a whole N = 18,000 flight (4 km survey, {count} estimates): {secs:.1f} s, "
          f"tracemalloc peak {peak:.0f} MB, process max RSS {rss:.0f} MB")
    print("per-update latency at N = 3,600 samples (60 updates, 2.5 km survey, sigma 4 dB):")
    for m, att in (("svd", False), ("paper", False), ("ml", False), ("ml", True)):
        t = latency(m, attitude=att)
        name = m + (" + attitude" if att else "")
        print(f"  {name:<15} p50 {np.percentile(t, 50):7.2f} ms  p99 {np.percentile(t, 99):7.2f} ms  "
              f"max {t.max():7.2f} ms")


if __name__ == "__main__":
    main()

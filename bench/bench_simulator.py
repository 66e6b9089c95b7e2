"""Simulator throughput: a one-hour, 4-channel flight (gtu-sim: 3 targets + beacon) computed and written as a
tlog with no pacing. Prints figures; never passes or fails on time.

    .venv/bin/python -m bench.bench_simulator [--scenario gtu-sim] [--duration 3600] [--seed 0]
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from rssiloc.services.simulator.api import simulate
from rssiloc.services.simulator.mavlink_out import Encoders, send


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="gtu-sim")
    p.add_argument("--duration", type=float, default=3600.0)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    t0 = time.perf_counter()
    result = simulate(args.scenario, args.seed, args.duration)
    t_sim = time.perf_counter() - t0
    channels = int(np.isfinite(result.scans.rssi_dbm).any(axis=0).sum())
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.tlog"
        t1 = time.perf_counter()
        with open(path, "wb") as tlog:
            stats = send(result, None, tlog, Encoders(), threading.Event(), speed=None)
        t_send = time.perf_counter() - t1
        size = path.stat().st_size
    total = t_sim + t_send
    flown = result.truth["duration_s"]
    print(f"scenario {args.scenario} seed {args.seed}: {flown:.0f} sim s, {channels} channels, "
          f"{result.scans.t_ns.size} scans, {stats.frames} frames, {size / 1e6:.1f} MB tlog")
    print(f"simulate() {t_sim:.2f} s, MAVLink+tlog {t_send:.2f} s ({stats.frames / t_send:,.0f} frames/s), "
          f"total {total:.2f} s = {flown / total:.0f}x real time")


if __name__ == "__main__":
    main()

"""Offline estimate of a long CSV: a 10 Hz all-day log (1,000,000 rows), wall seconds and peak RSS of
`rssiloc estimate FILE --json` (default method ml), with 1 channel and with 4. Prints figures; never passes or
fails on time.

    .venv/bin/python -m bench.bench_offline [--rows 1000000] [--channels 1,4] [--method ml] [--thinning-seeds 8]
                                            [--replay 36000]

--replay N times `rssiloc estimate FILE --json --all-iterations` (an estimate every 50 samples, as live) of an
N-sample flight with attitude: bench_estimator's flight (2.5 km lawnmower survey, 8 legs, sigma 4 dB, 1 s apart; at
N = 36,000 a reading every 0.55 m) and a 10 Hz flight at 20 m/s (a reading every 2 m and 0.1 s, this file's
lawnmower; at 10 Hz ml also searches the receiver's latency, up to 10 s, at every update), and checks that the
file's estimates equal the live engine's on the same samples (N <= 6,000 only: the live run takes as long).

--thinning-seeds N also measures what ml's thinning (ml.ML_MAX_SAMPLES: a longer series is fitted as runs of k
consecutive samples) costs in accuracy: N seeds of a 100,000-row log fitted whole and in runs of 5 (the 1M-row case's
ratio), errors to the truth.

The CSV is synthetic (tests/support/synthetic): a UAV at 20 m/s, 100 m up, flying a 3 km lawnmower over and
over, a reading every 0.1 s per channel (rows round-robin over the channels), log-distance RSSI with 6 dB of
Gaussian shadowing and GPS noise of 1.5 m, one transmitter per channel. The estimate runs as a child process, so
its peak RSS is its own (getrusage of the child).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rssiloc.services.estimator.pathloss import distance_to_rssi
from rssiloc.services.runtime.geo.frame import LocalFrame, geodesic_distance_m
from tests.support.synthetic import T0_NS, lawnmower_xy

CENTRE = (40.806, 29.359)
SPEED_MPS = 20.0
RATE_HZ = 10.0
SIDE_M = 3000.0
LEGS = 10
HEIGHT_M = 100.0


def transmitters(channels: int) -> list[tuple[float, float]]:
    """(east, north) m of each channel's transmitter from CENTRE."""
    return [(400.0 * np.cos(a), 300.0 * np.sin(a)) for a in np.linspace(0.3, 2 * np.pi + 0.3, channels,
                                                                        endpoint=False)]


def write_csv(path: Path, rows: int, channels: int, seed: int = 0) -> list[tuple[float, float]]:
    """A `rows`-row CSV (time_s,lat,lon,alt_m,channel,rssi_dbm): scans at RATE_HZ, one row per channel per scan.
    Returns each channel's transmitter (lat, lon)."""
    rng = np.random.default_rng(seed)
    scans = -(-rows // channels)
    lap_m = SIDE_M * LEGS + SIDE_M  # the legs and the cross-track steps, roughly
    per_lap = int(lap_m / SPEED_MPS * RATE_HZ)
    x1, y1 = lawnmower_xy(per_lap, SIDE_M, LEGS)
    reps = -(-scans // per_lap)
    x = np.tile(x1, reps)[:scans] + rng.normal(0.0, 1.5, scans)
    y = np.tile(y1, reps)[:scans] + rng.normal(0.0, 1.5, scans)
    frame = LocalFrame(*CENTRE)
    lat, lon = frame.to_geodetic(x, y)
    t = (T0_NS + np.arange(scans, dtype=np.int64) * int(1e9 / RATE_HZ)) / 1e9
    txs = transmitters(channels)
    cols = []
    for ch, (tx, ty) in enumerate(txs):
        d = np.sqrt((x - tx) ** 2 + (y - ty) ** 2 + HEIGHT_M**2)
        rssi = distance_to_rssi(d, -45.0, 100.0, 2.3) + rng.normal(0.0, 6.0, scans)
        cols.append(np.column_stack((t, lat, lon, np.full(scans, HEIGHT_M), np.full(scans, ch), np.round(rssi, 1))))
    table = np.stack(cols, axis=1).reshape(-1, 6)[:rows]  # scan-major: every channel of a scan, then the next
    with open(path, "w") as fh:
        fh.write("time_s,lat,lon,alt_m,channel,rssi_dbm\n")
        np.savetxt(fh, table, fmt=["%.1f", "%.8f", "%.8f", "%.1f", "%d", "%.1f"], delimiter=",")
    tx_ll = frame.to_geodetic([p[0] for p in txs], [p[1] for p in txs])
    return list(zip(tx_ll[0].tolist(), tx_ll[1].tolist(), strict=True))


def run_estimate(cmd: list[str], workdir: Path) -> tuple[float, float, int, str, float]:
    """(wall s, the child's own peak RSS MB, exit status, stdout, the child's CPU s: user + system, what a shared
    machine's other jobs do not inflate) of one command."""
    t0 = time.perf_counter()
    with open(workdir / "out.json", "w+") as out, open(workdir / "err.txt", "w+") as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, env={**os.environ, "OMP_NUM_THREADS": "1"})
        _pid, status, usage = os.wait4(proc.pid, 0)  # this child's rusage alone, not every child's maximum
        proc.returncode = code = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - t0
        out.seek(0)
        err.seek(0)
        if code not in (0, 1):
            sys.stderr.write(err.read())
        return wall, usage.ru_maxrss / 1024, code, out.read(), usage.ru_utime + usage.ru_stime


def thinning_accuracy(seeds: int, rows: int = 100_000, k: int = 5) -> None:
    """ml on `rows` samples whole and thinned k-fold (ML_MAX_SAMPLES set to rows // k), per seed: error m and 95%
    radius m, and whether the radius covers the truth."""
    from rssiloc.services.estimator import ml
    from rssiloc.services.estimator.track import Track

    whole: list[tuple[float, float, float]] = []  # (error m, 95% radius m, fit s) per seed
    thin: list[tuple[float, float, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(seeds):
            path = Path(tmp) / "log.csv"
            (tx,) = write_csv(path, rows, 1, seed=seed)
            from rssiloc.services.offline.loaders import load_csv

            c = load_csv(path).columns
            tr = Track()
            tr.extend(c.t_ns, c.lat, c.lon, c.rel_alt_m, c.rssi_dbm)
            assert tr.frame is not None
            for cap, acc in ((rows, whole), (rows // k, thin)):
                t0 = time.perf_counter()
                rd = ml.Readings(tr.x, tr.y, tr.rel_alt_m, tr.rssi_dbm, sample_interval_s=0.1)
                sol = ml.ml_estimate(rd, ml.weak_prior(), ml.FitOptions(max_samples=cap))
                secs = time.perf_counter() - t0
                lat, lon = tr.frame.to_geodetic([sol.x], [sol.y])
                err = float(geodesic_distance_m(lat[0], lon[0], *tx))
                acc.append((err, sol.radius95_m, secs))
    for name, acc in (("whole", whole), (f"runs of {k}", thin)):
        e = np.array([a[0] for a in acc])
        r = np.array([a[1] for a in acc])
        print(f"  ml on {rows:,} rows, {name:<9}: median error {np.median(e):.2f} m, max {e.max():.2f} m, median 95% "
              f"radius {np.median(r):.2f} m, covered {int((e <= r).sum())}/{e.size}, "
              f"{np.mean([a[2] for a in acc]):.1f} s per fit", flush=True)


def write_flight_csv(path: Path, samples: list) -> None:
    """Samples (RssiSample with attitude) as the offline CSV with the attitude columns."""
    with open(path, "w") as fh:
        fh.write("time_s,lat,lon,alt_m,channel,rssi_dbm,roll_deg,pitch_deg,yaw_deg\n")
        for s in samples:
            fh.write(f"{s.t_ns / 1e9:.3f},{s.lat:.9f},{s.lon:.9f},{s.rel_alt_m:.2f},{s.channel},{s.rssi_dbm:.3f},"
                     f"{s.roll_deg:.3f},{s.pitch_deg:.3f},{s.yaw_deg:.3f}\n")


def replay(n: int) -> None:
    """`rssiloc estimate --all-iterations` of n-sample flights: wall s, peak RSS, estimates; live == file check."""
    from rssiloc.schemas.messages import RssiSample
    from rssiloc.services.estimator.engine import EngineConfig, Estimator
    from rssiloc.services.offline.loaders import load
    from tests.support.synthetic import flight

    f = flight(40.806, 29.359, n=n, sigma_db=4.0, seed=1, side_m=2500.0)  # bench_estimator's
    rng = np.random.default_rng(3)
    x, y = lawnmower_xy(n, SIDE_M * n / 36_000, LEGS)  # ~2 m between readings: 20 m/s at 10 Hz
    g = flight(40.806, 29.359, n=n, sigma_db=4.0, seed=2, xy=(x + rng.normal(0, 1.5, n), y + rng.normal(0, 1.5, n)))
    g = dataclasses.replace(g, t_ns=g.t_ns[0] + np.arange(n, dtype=np.int64) * 100_000_000)  # 10 Hz: the lag search
    for name, fl in (("bench_estimator's flight", f), ("10 Hz at 20 m/s", g)):
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "flight.csv"
            write_flight_csv(path, fl.samples(attitude=True))
            cmd = [sys.executable, "-m", "rssiloc", "estimate", str(path), "--json", "--all-iterations"]
            wall, rss, code, out, cpu = run_estimate(cmd, Path(tmp))
            ests = json.loads(out)["estimates"] if code in (0, 1) else []
            err = (float(geodesic_distance_m(ests[-1]["lat"], ests[-1]["lon"], fl.tx_lat, fl.tx_lon))
                   if ests else float("nan"))
            same = "not checked (N > 6,000)"
            if n <= 6000:
                eng = Estimator(EngineConfig(site="offline", methods=("ml",)))
                samples: list[RssiSample] = load(path).columns.samples()
                live = [e for s in samples for e in eng.on_sample(s).estimates]
                keys = ("lat", "lon", "radius95_m", "cov_ee_m2", "n_samples", "p0_dbm", "n")
                same = str(len(live) == len(ests) and all(all(getattr(a, k) == b[k] for k in keys)
                                                          for a, b in zip(live, ests, strict=True)))
            print(f"{name}, N = {n:,}\n  $ rssiloc estimate flight.csv --json --all-iterations\n  {wall:.1f} s "
                  f"({cpu:.1f} s CPU), peak RSS {rss:.0f} MB, exit {code}, {len(ests)} estimates, last error "
                  f"{err:.1f} m, live == file: {same}", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rows", type=int, default=1_000_000)
    p.add_argument("--channels", default="1,4", help="comma list of channel counts to run (default 1,4; '' none)")
    p.add_argument("--method", default="ml")
    p.add_argument("--thinning-seeds", type=int, default=0, help="also measure ml's thinning on N seeds (default 0)")
    p.add_argument("--replay", type=int, default=0, help="also time --all-iterations on N-sample flights (default 0)")
    args = p.parse_args()
    if args.replay:
        replay(args.replay)
    if args.thinning_seeds:
        print(f"ml's thinning, {args.thinning_seeds} seeds:", flush=True)
        thinning_accuracy(args.thinning_seeds)
    for channels in (int(c) for c in args.channels.split(",") if c.strip()):
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / f"log-{channels}ch.csv"
            t0 = time.perf_counter()
            txs = write_csv(path, args.rows, channels)
            gen = time.perf_counter() - t0
            cmd = [sys.executable, "-m", "rssiloc", "estimate", str(path), "--json", "--method", args.method]
            wall, rss, code, out, cpu = run_estimate(cmd, Path(tmp))
            errs = []
            if code in (0, 1):
                for e in json.loads(out)["estimates"]:
                    tx = txs[e["channel"]]
                    errs.append(f"ch{e['channel']} {e['method']} "
                                f"{float(geodesic_distance_m(e['lat'], e['lon'], *tx)):.1f} m")
            print(f"{args.rows:,} rows, {channels} channel(s) ({path.stat().st_size / 1e6:.0f} MB, written in "
                  f"{gen:.1f} s)\n  $ rssiloc estimate {path.name} --json --method {args.method}\n"
                  f"  {wall:.1f} s ({cpu:.1f} s CPU), peak RSS {rss:.0f} MB, exit {code}; errors: "
                  f"{', '.join(errs) or 'none'}", flush=True)


if __name__ == "__main__":
    main()

"""Closed-loop search on ArduPilot SITL (issue 25 item 5): the planner against the scenario's lawnmower, both flown by
the real ArduCopter, the radio world following it (tests/support/sitl_flight.py: every piece a real process).

    .venv/bin/python -m bench.bench_sitl [--seeds 10] [--first-seed 0] [--worlds none,two-scale]
        [--strategies info,lawnmower] [--budget-s 600] [--speedup 5] [--scenario afar|gtu-sim] [--save F] [--load F]

The planner flies `rssiloc planner --engage` through `ingest --accept-commands`; the lawnmower is the afar survey
uploaded as a mission and flown in AUTO (ingest never commands; its legs only: our simulator's lawnmower first circles
the beacon, 25-46 s into afar seed 0's flight, airborne at 14 s). Per flight: the ml estimate's error at 3 and 10
minutes after take-off (the first sample at 90% of the search altitude), the truth inside its 95% circle at both
marks, commands refused by ArduPilot (a rejected or unanswered go-to) and those ingest's gate did not send (each
with its reason in the saved rows), FENCE_STATUS breaches, and the wall time; a saved row also holds every
estimate as (s after take-off, error m, 95% radius m) and liftoff_s, the take-off mark's lead over the first sample
1 m up (bench_search counts from the flight's start). The same seeds on
the project's own simulator: `bench_search --scenarios afar --worlds ... --strategies info,lawnmower` (the gap
between the two is our model of the autopilot against the real one). Without the SITL binary it says so and exits
bench.SKIPPED (3).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench import SKIPPED
from bench.model_gap import model_gap
from rssiloc.services.runtime.geo.frame import haversine_m
from tests.harness import LocalBus
from tests.support.sitl import sitl_dir
from tests.support.sitl_flight import NS, SitlFlight, fly_sitl

MARKS_S = (180.0, 600.0)
FOUND_R_M = 20.0


def score(f: SitlFlight) -> list[dict[str, Any]]:
    """The flight's figures (module docstring) per target transmitter, JSON-ready."""
    assert f.truth is not None
    rows: list[dict[str, Any]] = []
    gap = model_gap(f, MARKS_S[-1])
    for tx in (t for t in f.truth.transmitters if t.role == "target"):
        ml = [e for e in f.estimates if e.channel == tx.channel]
        row: dict[str, Any] = {"scenario": f.scenario, "strategy": f.strategy, "seed": f.seed,
                                  "world": f.world or "none", "channel": tx.channel, "commands": len(f.commands),
                                  "wall_s": round(f.wall_s, 1),
                                  "not_accepted": sum(a.result != "accepted" for a in f.acks),
                                  "autopilot_refused": sum(a.result in ("rejected", "timeout") for a in f.acks),
                                  "refusals": sorted({f"{a.result}: {a.detail or ''}"[:80] for a in f.acks
                                                      if a.result != "accepted"})[:5],
                                  "breaches": int(getattr(f.fence_status, "breach_count", 0) or 0)}
        # bench_search's "verified found": the first estimate with radius95 <= 20 m and a true error <= 20 m
        verified = next(((e.t_ns - f.airborne_ns) / NS for e in ml if (e.radius95_m or math.inf) <= FOUND_R_M
                         and haversine_m(e.lat, e.lon, tx.lat, tx.lon) <= FOUND_R_M), math.inf)
        declared = next(((p.t_ns - f.airborne_ns) / NS for p in f.plans if tx.channel in p.found), math.inf)
        row["verified_found_s"], row["declared_found_s"] = round(verified, 1), round(declared, 1)
        for mark in MARKS_S:
            upto = [e for e in ml if e.t_ns <= f.airborne_ns + int(mark * NS)]
            if not upto:
                row[f"err_{mark:.0f}"], row[f"cov_{mark:.0f}"] = math.inf, False
                continue
            e = upto[-1]
            err = float(haversine_m(e.lat, e.lon, tx.lat, tx.lon))
            row[f"err_{mark:.0f}"] = round(err, 1)
            row[f"cov_{mark:.0f}"] = bool(err <= (e.radius95_m if e.radius95_m is not None else math.inf))
        # the whole history, for other marks and for bench_search's (counted from about lift-off: liftoff_s earlier)
        row["liftoff_s"] = round((f.airborne_ns - f.liftoff_ns) / NS, 1)
        row["path_m"] = round(path_m(f, MARKS_S[-1]), 0)
        if gap is not None:  # our simulator's aircraft fed the same go-tos (bench/model_gap.py)
            row["model_gap"] = {k: round(v, 1) for k, v in dataclasses.asdict(gap).items()}
        row["hist"] = [[round((e.t_ns - f.airborne_ns) / NS, 1),
                        round(float(haversine_m(e.lat, e.lon, tx.lat, tx.lon)), 1),
                        None if e.radius95_m is None else round(e.radius95_m, 1)] for e in ml]
        rows.append(row)
    return rows


def path_m(f: SitlFlight, upto_s: float) -> float:
    """The distance flown over the ground (m) from the first scan to upto_s after take-off, scan to scan."""
    t = np.array([p[0] for p in f.track], dtype=np.int64)
    keep = t <= f.airborne_ns + int(upto_s * NS)
    lat, lon = (np.array([p[k] for p in f.track], dtype=float)[keep] for k in (1, 2))
    return float(np.sum(haversine_m(lat[:-1], lon[:-1], lat[1:], lon[1:]))) if lat.size > 1 else 0.0


def per_flight(rows: list[dict[str, Any]], key: str) -> int:
    """A flight's count (not a target's) summed over the flights the rows come from."""
    return sum({(r["seed"], r["world"], r["strategy"]): int(r.get(key, 0)) for r in rows}.values())


def _km(rows: list[dict[str, Any]]) -> str:
    kept = [float(r["path_m"]) for r in rows if "path_m" in r]
    return f"{np.mean(kept) / 1000.0:.1f}" if kept else "n/a"  # rows saved before it was kept: n/a


def found(rows: list[dict[str, Any]]) -> str:
    """How many targets were verified found by 10 minutes, and their median time."""
    if any("verified_found_s" not in r for r in rows):
        return "n/a"  # rows saved before the benchmark recorded it
    t = [float(r["verified_found_s"]) for r in rows]
    hit = [v for v in t if v <= MARKS_S[-1]]
    return f"{len(hit)}/{len(t)}" + (f" ({np.median(hit):.0f} s)" if hit else "")


def summarise(rows: list[dict[str, Any]]) -> None:
    print("| world | strategy | targets | median err 3 / 10 min m | p90 10 min | 95% coverage 3 / 10 min | commands "
          "refused by ArduPilot / not sent by ingest's gate | fence breaches | verified found by 10 min (median s) | "
          "wall s per flight | km flown in 10 min |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for world in sorted({r["world"] for r in rows}):
        for st in sorted({r["strategy"] for r in rows}):
            rs = [r for r in rows if r["world"] == world and r["strategy"] == st]
            if not rs:
                continue
            e3, e10 = (np.array([float(r[k]) for r in rs]) for k in ("err_180", "err_600"))
            print(f"| {world} | {st} | {len(rs)} | {np.median(e3):.0f} / {np.median(e10):.0f} | "
                  f"{np.quantile(e10, 0.9):.0f} | {np.mean([r['cov_180'] for r in rs]):.2f} / "
                  f"{np.mean([r['cov_600'] for r in rs]):.2f} | {per_flight(rs, 'autopilot_refused')} / "
                  f"{per_flight(rs, 'not_accepted') - per_flight(rs, 'autopilot_refused')} | "
                  f"{per_flight(rs, 'breaches')} | {found(rs)} | {np.mean([float(r['wall_s']) for r in rs]):.0f} | "
                  f"{_km(rs)} |")
        by = {st: {(r["seed"], r.get("channel")): float(r["err_600"]) for r in rows
                   if r["world"] == world and r["strategy"] == st} for st in ("info", "lawnmower")}
        paired = [e / max(by["lawnmower"][k], 1e-9) for k, e in by["info"].items() if k in by["lawnmower"]]
        if paired:
            p = np.array(paired)
            print(f"\n{world}: info / lawnmower at 10 min, paired over {len(p)} targets: median {np.median(p):.2f}, "
                  f"worse than 1.25x on {np.mean(p > 1.25):.0%}\n")
        gaps = list({(r["seed"], r["strategy"]): r["model_gap"] for r in rows
                     if r["world"] == world and "model_gap" in r}.values())
        if gaps:
            med = {k: float(np.median([g[k] for g in gaps])) for k in ("gap_median_m", "gap_p90_m")}
            print(f"{world}: our simulator's aircraft fed the same go-tos, over {len(gaps)} flights: it flew "
                  f"{np.mean([g['model_path_m'] for g in gaps]) / 1000:.2f} km against SITL's "
                  f"{np.mean([g['sitl_path_m'] for g in gaps]) / 1000:.2f} km; the tracks apart by a median "
                  f"{med['gap_median_m']:.1f} m (p90 {med['gap_p90_m']:.1f}); "
                  f"{sum(g['rejected'] for g in gaps)} go-tos it refused\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_sitl", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--first-seed", type=int, default=0, help="fly seeds first-seed .. first-seed + seeds - 1 "
                   "(to resume a --save, or to add seeds to it)")
    p.add_argument("--worlds", default="none,two-scale")
    p.add_argument("--strategies", default="info,lawnmower")
    p.add_argument("--budget-s", type=float, default=600.0)
    p.add_argument("--speedup", type=float, default=5.0)
    p.add_argument("--scenario", choices=("afar", "gtu-sim"), default="afar",
                   help="afar on ArduCopter (default) or gtu-sim on ArduPlane")
    p.add_argument("--save", type=Path, default=None, help="append each flight's row to this JSON-lines file")
    p.add_argument("--load", type=Path, default=None, help="only summarise the rows of an earlier --save")
    args = p.parse_args(argv)
    if args.load is not None:
        summarise([r for r in map(json.loads, args.load.read_text().splitlines()) if "failed" not in r])
        return 0
    if not os.access(sitl_dir() / "arducopter", os.X_OK):
        print(f"bench_sitl: ArduPilot SITL not found at {sitl_dir() / 'arducopter'} (RSSILOC_SITL): nothing measured")
        return SKIPPED
    rows: list[dict[str, Any]] = []
    t0 = time.monotonic()
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        for world in args.worlds.split(","):
            for st in args.strategies.split(","):
                with tempfile.TemporaryDirectory() as tmp:
                    bus = LocalBus.start_router(Path(tmp))
                    try:
                        f = fly_sitl(bus, Path(tmp), st, seed, None if world == "none" else world,
                                     budget_s=args.budget_s, speedup=args.speedup,
                                     wall_limit_s=args.budget_s / args.speedup * 3 + 60, scenario=args.scenario)
                        got = score(f)
                    except (AssertionError, RuntimeError, OSError, ValueError) as exc:  # a row says why; go on
                        got = [{"strategy": st, "seed": seed, "world": world,
                                "failed": f"{type(exc).__name__}: {exc}"[:500]}]
                    finally:
                        bus.close()
                rows += got
                for row in got:
                    print(json.dumps(row), file=sys.stderr, flush=True)
                    if args.save:
                        with open(args.save, "a") as out:
                            out.write(json.dumps(row) + "\n")
    done = [r for r in rows if "failed" not in r]
    autopilot = "ArduPlane" if args.scenario == "gtu-sim" else "ArduCopter"
    print(f"{args.scenario} on {autopilot} SITL at speedup {args.speedup:g}, {args.seeds} seeds, "
          f"{args.budget_s:.0f} s after take-off; {len(rows) - len(done)} of {len(rows)} rows failed to fly\n")
    summarise(done)
    print(f"{len(rows)} rows (targets x flights) in {time.monotonic() - t0:.0f} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

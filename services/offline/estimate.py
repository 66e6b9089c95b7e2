"""`rssiloc estimate FILE`: estimate transmitter positions from a recorded file, with the live engine.

The samples go through exactly the engine the live service runs (engine.Estimator), in file order, so a file gives
the estimates a live run on the same samples gave. The result per (channel, method) is the last estimate, i.e. the
one at the last complete iteration (samples beyond the last multiple of --every are not used, as live).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from schemas.messages import Calibration, Estimate, RssiSample
from services.estimator.cli_args import (
    add_calibration_args,
    add_method_args,
    engine_config,
    parse_beacon,
    parse_channels,
    parse_methods,
)
from services.estimator.engine import DEFAULT_METHOD, EngineConfig, Estimator
from services.estimator.selfcal import self_calibrate
from services.offline.loaders import load
from services.runtime.geo import LocalFrame
from services.runtime.service import add_common_args, setup_logging

log = logging.getLogger("rssiloc.estimate")

CALIBRATION_HELP = """calibration, first found wins:
  1. --p0 --d0 --n given here;
  2. a Calibration recorded in the file (MCAP);
  3. with --beacon CHANNEL,LAT,LON[,H]: P0 at d0=100 m and n fitted on the beacon's samples during the first
     loiter (circling detected in the track), n from --n-prior when the loiter's ranges are too uniform;
  4. otherwise a self-calibration per channel: P0, n and the transmitter position fitted jointly to all that
     channel's samples by robust non-linear least squares (source "self"; only P0 and n are kept).
The default method, ml, fits P0 and n itself (a calibration above is only its prior) and reports a 95% radius."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rssiloc estimate", description=__doc__, epilog=CALIBRATION_HELP,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", type=Path, metavar="FILE",
                   help="CSV (time_s,lat,lon,alt_m,channel,rssi_dbm; alt_m above home) or rssiloc MCAP")
    p.add_argument("--method", action="append", type=parse_methods, default=None, metavar="svd|paper|...|all",
                   help=f"method(s), comma list or all (repeatable; default {DEFAULT_METHOD})")
    p.add_argument("--channels", type=parse_channels, default=None, metavar="0,1|all", help="default all")
    p.add_argument("--beacon", type=parse_beacon, default=None, metavar="CHANNEL,LAT,LON[,HEIGHT_M]",
                   help="reference transmitter of known position (see calibration below)")
    p.add_argument("--json", action="store_true", help='stdout: exactly one JSON object {"estimates": [...]}')
    add_calibration_args(p)
    add_method_args(p)
    add_common_args(p, zenoh_flags=False)
    return p


def self_calibrations(samples: list[RssiSample], config: EngineConfig) -> list[Calibration]:
    by: dict[tuple[str, int], list[RssiSample]] = defaultdict(list)
    for s in samples:
        if config.beacon is not None and s.channel == config.beacon.channel:
            continue
        if config.channels is None or s.channel in config.channels:
            by[(s.vehicle, s.channel)].append(s)
    cals = []
    for (vehicle, channel), ss in sorted(by.items()):
        if len(ss) < 5:
            continue
        lat = np.array([s.lat for s in ss])
        lon = np.array([s.lon for s in ss])
        x, y = LocalFrame.centred_on(lat, lon).to_local(lat, lon)
        dz = np.array([s.rel_alt_m for s in ss]) - config.tx_height_m
        fit = self_calibrate(x, y, dz, np.array([s.rssi_dbm for s in ss]), config.n_prior)
        log.info("channel %d self-calibration: P0=%.1f dBm at %.0f m, n=%.2f, sigma %.1f dB", channel, fit.p0_dbm,
                 fit.d0_m, fit.n, fit.sigma_db)
        cals.append(Calibration(ss[-1].t_ns, vehicle, channel, fit.p0_dbm, fit.d0_m, fit.n, min(fit.sigma_db, 100.0),
                                fit.n_samples, "self"))
    return cals


def estimate_file(path: Path, config: EngineConfig) -> tuple[list[Estimate], dict[str, int]]:
    """All final estimates of a file, sorted by (vehicle, channel, method), and the rejected-row counts."""
    loaded = load(path)
    engine = Estimator(config)
    if config.fixed is None:
        cals = loaded.calibrations
        if not cals and config.beacon is None and set(config.methods) != {"ml"}:  # ml self-calibrates
            cals = self_calibrations(loaded.samples, config)
        for cal in cals:
            engine.on_calibration(cal)
    last: dict[tuple[str, int, str], Estimate] = {}
    for s in loaded.samples:
        for e in engine.on_sample(s).estimates:
            last[(e.vehicle, e.channel, e.method)] = e
    return [last[k] for k in sorted(last)], dict(loaded.rejected)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging(args.log_level if not args.json else max(args.log_level, "WARNING", key=_level))
    config = engine_config(parser, args, "offline")
    try:
        estimates, rejected = estimate_file(args.file, config)
    except (OSError, ValueError) as exc:
        print(f"rssiloc estimate: {exc}", file=sys.stderr)
        return 2
    if rejected:
        total = sum(rejected.values())
        detail = ", ".join(f"{k} {v}" for k, v in sorted(rejected.items()))
        print(f"rssiloc estimate: skipped {total} bad rows ({detail})", file=sys.stderr)
    if args.json:
        rows = [{k: v for k, v in dataclasses.asdict(e).items() if k != "site"} for e in estimates]
        json.dump({"estimates": rows}, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(f"{'channel':>7} {'method':<10} {'lat':>12} {'lon':>13} {'r95_m':>7} {'iter':>5} {'nodes':>6} "
              f"{'samples':>8} cal")
        for e in estimates:
            r95 = f"{e.radius95_m:7.1f}" if e.radius95_m is not None else f"{'-':>7}"
            print(f"{e.channel:>7} {e.method:<10} {e.lat:>12.7f} {e.lon:>13.7f} {r95} {e.iteration:>5} {e.n_nodes:>6} "
                  f"{e.n_samples:>8} {e.calibration_source} (P0 {e.p0_dbm:.1f} dBm at {e.d0_m:.0f} m, n {e.n:.2f})")
    if not estimates:
        print(f"rssiloc estimate: no estimate (fewer than {args.every} samples per channel, or no calibration)",
              file=sys.stderr)
    return 0


def _level(name: str) -> int:
    return int(getattr(logging, name))


if __name__ == "__main__":
    raise SystemExit(main())

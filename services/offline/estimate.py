"""`rssiloc estimate FILE`: estimate transmitter positions from a recorded file, with the live engine.

The samples go through exactly the engine the live service runs (engine.Estimator), in file order, so a file gives
the estimates a live run on the same samples gave. The result per (channel, method) is the last estimate, i.e. the
one at the last complete iteration (samples beyond the last multiple of --every are not used, as live); a channel
with fewer readings than one iteration (but at least engine.MIN_SHORT_TRACK) gets its ml/svd estimate from all of
them; a method that has no estimate is reported as skipped, with the reason. --all-iterations gives every iteration's
estimate instead (one every --every samples, in order), exactly as the live estimator published them. Rows that
cannot be readings are skipped and counted, never the whole file.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import numpy as np

from rssiloc.schemas.messages import Calibration, Estimate, RssiSample
from rssiloc.services.estimator.cli_args import (
    add_calibration_args,
    add_method_args,
    engine_config,
    parse_beacon,
    parse_channels,
    parse_methods,
)
from rssiloc.services.estimator.engine import (
    DEFAULT_METHOD,
    METHOD_TABLE,
    MIN_SHORT_TRACK,
    EngineConfig,
    Estimator,
    Rejected,
)
from rssiloc.services.estimator.paper import spread_ratio
from rssiloc.services.estimator.selfcal import self_calibrate
from rssiloc.services.offline.loaders import Columns, Loaded, load
from rssiloc.services.runtime.bus.service import add_common_args, one_line_errors, setup_logging
from rssiloc.services.runtime.geo.frame import LocalFrame

log = logging.getLogger("rssiloc.estimate")

# paper re-clusters every sample so far at each iteration, O(N^2 / every) per channel: 8.6 s at 20,000 samples
# (every 50) here, so ~1 min at this limit; above it a channel's paper estimate is skipped, with the reason
PAPER_MAX_SAMPLES = 50_000

CALIBRATION_HELP = """calibration, first found wins:
  1. --p0 --d0 --n given here;
  2. a Calibration recorded in the file (MCAP);
  3. with --beacon CHANNEL,LAT,LON[,H]: P0 at d0=100 m and n fitted on the beacon's samples during the first
     loiter (circling detected in the track), n from --n-prior when the loiter's ranges are too uniform;
  4. otherwise a self-calibration per channel: P0, n and the transmitter position fitted jointly to all that
     channel's samples by robust non-linear least squares (source "self"; only P0 and n are kept).
The default method, ml, fits P0 and n itself (a calibration above is only its prior) and reports a 95% radius.

input: rows that cannot be readings (unparsable, not finite, 0/0, out of range, within 0.1 deg of a pole, longer
than 131,072 characters) are skipped and counted on stderr; a UTF-8 byte-order mark is accepted.
a method with no estimate for a channel is named on stderr with the reason (and in --json, under "skipped").

exit status: 0 at least one estimate; 1 no estimate (each reason on stderr); 2 usage or file error."""


@dataclass(frozen=True)
class Skipped:
    """A (vehicle, channel, method) the file has samples for but no estimate, and why."""

    vehicle: str
    channel: int
    method: str
    reason: str


@dataclass
class FileResult:
    estimates: list[Estimate] = field(default_factory=list)
    skipped: list[Skipped] = field(default_factory=list)
    rejected: dict[str, int] = field(default_factory=dict)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rssiloc estimate", description=__doc__, epilog=CALIBRATION_HELP,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", type=Path, metavar="FILE",
                   help="CSV (time_s,lat,lon,alt_m,channel,rssi_dbm; alt_m above home), rssiloc MCAP or tlog")
    p.add_argument("--method", action="append", type=parse_methods, default=None, metavar="svd|paper|...|all",
                   help=f"method(s), comma list or all (repeatable; default {DEFAULT_METHOD})")
    p.add_argument("--channels", type=parse_channels, default=None, metavar="0,1|all", help="default all")
    p.add_argument("--beacon", type=parse_beacon, default=None, metavar="CHANNEL,LAT,LON[,HEIGHT_M]",
                   help="reference transmitter of known position (see calibration below)")
    p.add_argument("--all-iterations", action="store_true",
                   help="every iteration's estimate (one per --every samples, as live), not only the last")
    p.add_argument("--json", action="store_true",
                   help='stdout: exactly one JSON object {"estimates": [...], "skipped": [...], "rejected": {...}}')
    add_calibration_args(p)
    add_method_args(p)
    add_common_args(p, zenoh_flags=False)
    return one_line_errors(p)


def self_calibrations(samples: list[RssiSample] | Columns, config: EngineConfig) -> list[Calibration]:
    """A self-calibration per (vehicle, channel) with at least 5 samples (the beacon's and filtered channels
    excluded)."""
    cols = samples if isinstance(samples, Columns) else Columns.from_samples(samples)
    cals = []
    for (vehicle, channel), rows in _groups(cols, config, fused=False):
        if config.beacon is not None and channel == config.beacon.channel:
            continue
        if rows.size < 5:
            continue
        lat, lon = cols.lat[rows], cols.lon[rows]
        x, y = LocalFrame.centred_on(lat, lon).to_local(lat, lon)
        dz = cols.rel_alt_m[rows] - config.tx_height_m
        fit = self_calibrate(x, y, dz, cols.rssi_dbm[rows], config.n_prior)
        log.info("channel %d self-calibration: P0=%.1f dBm at %.0f m, n=%.2f, sigma %.1f dB", channel, fit.p0_dbm,
                 fit.d0_m, fit.n, fit.sigma_db)
        cals.append(Calibration(int(cols.t_ns[rows[-1]]), vehicle, channel, fit.p0_dbm, fit.d0_m, fit.n,
                                min(fit.sigma_db, 100.0), fit.n_samples, "self"))
    return cals


def _groups(cols: Columns, config: EngineConfig, fused: bool) -> list[tuple[tuple[str, int], np.ndarray]]:
    """Row indices (file order) of each track: (vehicle, channel), or (fuse group, channel) when `fused` and the
    config fuses; sorted by key; channels outside --channels left out."""
    veh = np.zeros_like(cols.vehicle) if fused and config.fuse else cols.vehicle
    key = veh * 256 + cols.channel
    out = []
    for k in np.unique(key):
        v, ch = divmod(int(k), 256)
        if config.channels is not None and ch not in config.channels:
            continue
        name = config.fuse if fused and config.fuse else cols.vehicles[v]
        assert name is not None
        out.append(((name, ch), np.flatnonzero(key == k)))
    return sorted(out, key=lambda g: g[0])


def estimate_loaded(loaded: Loaded, config: EngineConfig, all_iterations: bool = False) -> FileResult:
    """The final estimates of loaded samples (`all_iterations`: every iteration's, in order), sorted by (vehicle,
    channel, method), what was skipped and why, and the rejected-row counts."""
    cols = loaded.columns
    result = FileResult(rejected=dict(loaded.rejected))
    cals: list[Calibration] = []
    if config.fixed is None:
        cals = loaded.calibrations
        if not cals and config.beacon is None and set(config.methods) != {"ml"}:  # ml self-calibrates
            cals = self_calibrations(cols, config)
    beacon = np.zeros(cols.n, dtype=bool) if config.beacon is None else cols.channel == config.beacon.channel
    groups = _groups(cols.select(~beacon) if beacon.any() else cols, config, fused=True)
    sizes = {k: rows.size for k, rows in groups}
    papers = tuple(m for m in config.methods if m.startswith("paper"))
    too_big = {k for k, n in sizes.items() if n > PAPER_MAX_SAMPLES} if papers else set()
    runs: list[tuple[EngineConfig, set[tuple[str, int]]]] = [(config, set())]
    if too_big:  # paper apart, without the channels it cannot take; the other methods on every channel
        others = tuple(m for m in config.methods if m not in papers)
        runs = [(dataclasses.replace(config, methods=others), set())] if others else []
        runs.append((dataclasses.replace(config, methods=papers), too_big))
    for r, (run_config, skip) in enumerate(runs):
        engine = _run(cols, beacon, cals, run_config, skip, all_iterations)
        for reason, count in engine.rejected.items() if r == 0 else ():
            result.rejected[reason] = result.rejected.get(reason, 0) + count
        got = {(e.vehicle, e.channel, e.method) for e in engine.estimates}
        result.estimates.extend(engine.estimates)
        for (vehicle, channel), ch in sorted(engine.engine.channels.items()):
            for method in run_config.methods:
                if ch.track.n and (vehicle, channel, method) not in got:
                    result.skipped.append(Skipped(vehicle, channel, method, skip_reason(engine.engine, ch, method)))
        result.skipped.extend(
            Skipped(vehicle, channel, method, f"{sizes[(vehicle, channel)]:,} samples: more than {method}'s limit of "
                    f"{PAPER_MAX_SAMPLES:,} (it re-clusters every sample so far at each iteration, O(N^2)); use ml "
                    "or svd")
            for vehicle, channel in skip for method in run_config.methods)
    result.estimates.sort(key=lambda e: (e.vehicle, e.channel, e.method))
    result.skipped.sort(key=lambda s: (s.vehicle, s.channel, s.method))
    return result


@dataclass
class _Run:
    engine: Estimator
    estimates: list[Estimate]
    rejected: Counter[str]  # samples the engine left out, by reason (far_from_track: engine.MAX_TRACK_RADIUS_M)


def _run(cols: Columns, beacon: np.ndarray, cals: list[Calibration], config: EngineConfig,
         skip: set[tuple[str, int]], all_iterations: bool = False) -> _Run:
    """One engine over the file: calibrations, then the beacon's samples one by one (its loiter calibration then
    applies to each target channel as it is created), then each target track in bulk; `skip`: tracks left out;
    `all_iterations`: every iteration's estimates (Estimator.finish)."""
    engine = Estimator(config)
    for cal in cals:
        engine.on_calibration(cal)
    rejected: Counter[str] = Counter()
    if beacon.any():
        for s in cols.select(beacon).samples():
            try:
                engine.on_sample(s)
            except Rejected as exc:
                rejected[exc.reason] += 1
    tg = cols.select(~beacon) if beacon.any() else cols
    for (vehicle, channel), rows in _groups(tg, config, fused=True):
        if (vehicle, channel) not in skip:
            rejected["far_from_track"] += engine.extend(
                vehicle, channel, tg.t_ns[rows], tg.lat[rows], tg.lon[rows], tg.rel_alt_m[rows], tg.rssi_dbm[rows],
                np.radians(tg.attitude_deg[rows]))
    return _Run(engine, engine.finish(all_iterations).estimates, +rejected)


def skip_reason(engine: Estimator, ch: object, method: str) -> str:
    """Why `method` has no estimate for a channel of a finished engine (the engine's own rules, in words)."""
    from rssiloc.services.estimator.engine import _Channel

    assert isinstance(ch, _Channel)
    every = engine.config.every
    n = ch.track.n
    if n < every and (n < MIN_SHORT_TRACK or METHOD_TABLE[method].keeps_history):
        return (f"{n} samples: fewer than {MIN_SHORT_TRACK}" if n < MIN_SHORT_TRACK
                else f"{n} samples: fewer than one of {method}'s iterations (--every {every})")
    if method != "ml" and ch.active is None:
        return "no calibration: give --p0 --d0 --n or --beacon (a self-calibration needs 5 samples)"
    used = (n // every) * every
    if method == "svd" and spread_ratio(ch.track.x[:used], ch.track.y[:used]) < engine.config.paper.min_spread_ratio:
        return "the samples lie on a line: which side of it the transmitter is cannot be told"
    if method == "ml":
        return (f"no fit on {used} samples: too few distinct airborne positions or uncensored readings, or no "
                "finite solution (--log-level DEBUG shows the fit's reason)")
    return f"no usable solution on {used} samples (none finite, or implausibly far from the track)"


def run_file(path: Path, config: EngineConfig, all_iterations: bool = False) -> FileResult:
    return estimate_loaded(load(path), config, all_iterations)


def estimate_file(path: Path, config: EngineConfig) -> tuple[list[Estimate], dict[str, int]]:
    """All final estimates of a file, sorted by (vehicle, channel, method), and the rejected-row counts."""
    result = run_file(path, config)
    return result.estimates, result.rejected


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging(args.log_level if not args.json else max(args.log_level, "WARNING", key=_level))
    config = engine_config(parser, args, "offline")
    try:
        result = run_file(args.file, config, args.all_iterations)
    except (OSError, ValueError) as exc:
        print(f"rssiloc estimate: {exc}", file=sys.stderr)
        return 2
    estimates, rejected = result.estimates, result.rejected
    if rejected:
        total = sum(rejected.values())
        detail = ", ".join(f"{k} {v}" for k, v in sorted(rejected.items()))
        print(f"rssiloc estimate: skipped {total} bad rows ({detail})", file=sys.stderr)
    for sk in result.skipped:
        print(f"rssiloc estimate: no {sk.method} estimate for channel {sk.channel}"
              f"{'' if sk.vehicle == 'file' else f' of {sk.vehicle}'}: {sk.reason}", file=sys.stderr)
    if args.json:
        rows = [{k: v for k, v in msgspec.to_builtins(e).items() if k != "site"} for e in estimates]
        json.dump({"estimates": rows, "skipped": [dataclasses.asdict(sk) for sk in result.skipped],
                   "rejected": dict(sorted(rejected.items()))}, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(f"{'channel':>7} {'method':<10} {'lat':>12} {'lon':>13} {'r95_m':>7} {'iter':>5} {'nodes':>6} "
              f"{'samples':>8} cal")
        for e in estimates:
            r95 = f"{e.radius95_m:7.1f}" if e.radius95_m is not None else f"{'-':>7}"
            print(f"{e.channel:>7} {e.method:<10} {e.lat:>12.7f} {e.lon:>13.7f} {r95} {e.iteration:>5} {e.n_nodes:>6} "
                  f"{e.n_samples:>8} {e.calibration_source} (P0 {e.p0_dbm:.1f} dBm at {e.d0_m:.0f} m, n {e.n:.2f})")
    if not estimates:
        print("rssiloc estimate: no estimate" + ("" if result.skipped else " (the file has no usable samples)"),
              file=sys.stderr)
        return 1
    return 0


def _level(name: str) -> int:
    return int(getattr(logging, name))


if __name__ == "__main__":
    raise SystemExit(main())

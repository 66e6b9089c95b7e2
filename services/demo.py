"""`rssiloc demo`: the whole pipeline, for real, on this machine, then a table of results.

A Zenoh router on a free loopback port; the recorder, two estimators side by side on one bus (`onboard` running the
default maximum-likelihood method, as a companion computer would, and `gcs` running it beside plain SVD and the
paper's clustering method, for comparison), and ingest as separate processes, all clients of the router with
multicast scouting off; once their liveliness tokens are up, the simulator flies the `demo` scenario and sends its
MAVLink over UDP to ingest. When the flight is over and the last estimates are in, everything is stopped cleanly
(SIGTERM: the MCAP is finished), the MCAP is read back, and the table is printed: site, method, estimated lat/lon,
error to the simulated truth in metres, samples used, and the MCAP path.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh
from mcap.reader import make_reader

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Estimate
from rssiloc.schemas.validation import MessageError, decode
from rssiloc.services.runtime.bus.arg_types import integer, positive, seed
from rssiloc.services.runtime.bus.processes import LocalBus, free_port, spawn
from rssiloc.services.runtime.bus.service import one_line_errors, setup_logging
from rssiloc.services.runtime.foxglove.topics import is_map_topic
from rssiloc.services.runtime.geo.frame import haversine_m
from rssiloc.services.simulator.scenarios import SCENARIOS

log = logging.getLogger("rssiloc.demo")
SITES: tuple[tuple[str, tuple[str, ...]], ...] = (("onboard", ("ml",)), ("gcs", ("ml", "svd", "paper")))
EVERY = 50


MAX_SPEED = 1e6  # times real time, as `rssiloc simulate --speed`
PIPELINE_SPEED = 40.0  # the open-loop demo: estimates need not keep pace with the flight
# the closed loop: at 40x the estimator fell a minute of flight behind and the planner went stale (issue 26); at 10x
# it kept up on this 2-core machine
CLOSED_LOOP_SPEED = 10.0
MAX_TIMEOUT_S = 86_400.0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rssiloc demo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="exit status: 0 every estimate in; 1 the pipeline failed or an estimate is "
                                            "missing; 2 a bad flag")
    parser.add_argument("--scenario", default="demo", choices=sorted(SCENARIOS),
                        help="simulator scenario (default: demo)")
    parser.add_argument("--seed", type=seed, default=1, help="simulation seed (default: 1)")
    parser.add_argument("--speed", type=positive(MAX_SPEED), default=None,
                        help=f"simulation speed, times real time (default: {PIPELINE_SPEED:g}; --closed-loop "
                             f"{CLOSED_LOOP_SPEED:g}, as fast as the estimator keeps up on two cores)")
    parser.add_argument("--out-dir", type=Path, default=Path("out/demo"),
                        help="where files go (default: out/demo); an existing flight.mcap is kept and the new "
                             "recording gets the next free name, flight-1.mcap, ...")
    parser.add_argument("--timeout", type=positive(MAX_TIMEOUT_S), default=120.0,
                        help="give up after this many seconds")
    parser.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    parser.add_argument("--view-port", type=integer(0, 65535), default=0, metavar="PORT",
                        help="also run `rssiloc view` on 127.0.0.1:PORT during the flight (Foxglove's is 8765; "
                             "with a slower --speed to watch it); default 0: no live view")
    parser.add_argument("--closed-loop", action="store_true",
                        help="fly the afar search with the planner engaged, then the same seed on the lawnmower, and "
                             "print time-to-found and the errors at 3 and 10 minutes of both "
                             "(services/planner/closed_loop_demo.py; --scenario afar-twin flies it in the environment "
                             "measured at AERPAW, any other --scenario is afar; the planner refines after found)")
    return one_line_errors(parser)


def free_name(directory: Path, stem: str, suffix: str) -> Path:
    """directory/stem.suffix, or the first of stem-1, stem-2, ... that does not exist: a recording is never
    overwritten."""
    path, i = directory / f"{stem}{suffix}", 0
    while path.exists():
        i += 1
        path = directory / f"{stem}-{i}{suffix}"
    return path


class EstimateCollector:
    """The latest Estimate per (site, channel, method), as received on the bus."""

    def __init__(self) -> None:
        self.latest: dict[tuple[str, int, str], Estimate] = {}
        self.cond = threading.Condition()

    def on_sample(self, sample: zenoh.Sample) -> None:
        try:
            est = decode(Estimate, sample.payload.to_bytes())
        except MessageError as exc:
            log.warning("bad estimate on %s: %s", sample.key_expr, exc)
            return
        with self.cond:
            self.latest[(est.site, est.channel, est.method)] = est
            self.cond.notify_all()

    def wait_for(self, expected: dict[tuple[str, int, str], int], deadline: float) -> bool:
        """Wait until every (site, channel, method) has an estimate with at least the expected samples."""
        with self.cond:
            while True:
                done = all(k in self.latest and self.latest[k].n_samples >= n for k, n in expected.items())
                if done:
                    return True
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.cond.wait(min(left, 0.2))


def readings_per_channel(csv_path: Path) -> Counter[int]:
    with open(csv_path, newline="") as f:
        return Counter(int(row["channel"]) for row in csv.DictReader(f))


def mcap_summary(path: Path) -> Counter[str]:
    counts: Counter[str] = Counter()
    with open(path, "rb") as stream:
        for _schema, channel, _message in make_reader(stream).iter_messages():
            topic = channel.topic
            counts["map" if is_map_topic(topic) else topic.split("/")[2] if topic.count("/") >= 2 else topic] += 1
    return counts


def format_table(rows: list[dict[str, Any]]) -> str:
    head = (f"{'site':<8} {'method':<7} {'ch':>2} {'lat':>12} {'lon':>13} {'error_m':>8} {'r95_m':>7} "
            f"{'samples':>7} {'iter':>4}")
    lines = [head, "-" * len(head)]
    for r in rows:
        r95 = "-" if r["radius95_m"] is None else f"{r['radius95_m']:.1f}"
        lines.append(f"{r['site']:<8} {r['method']:<7} {r['channel']:>2} {r['lat']:>12.7f} {r['lon']:>13.7f} "
                     f"{r['error_m']:>8.1f} {r95:>7} {r['n_samples']:>7} {r['iteration']:>4}")
    return "\n".join(lines)


@dataclass
class DemoResult:
    """What a demo run produced: one row per (site, channel) estimate, and its files."""

    rows: list[dict[str, Any]]
    mcap_path: Path
    mcap_counts: Counter[str]
    truth: dict[str, Any]
    target_readings: int
    seconds: float
    complete: bool  # every estimator reached the expected sample count


def run_pipeline(args: argparse.Namespace) -> DemoResult:
    """Run the pipeline as processes; raise RuntimeError with the failing process's log when one fails."""
    out = args.out_dir.resolve()
    out.mkdir(parents=True, exist_ok=True)
    logs = out / "logs"
    truth_path, csv_path, mcap_path = out / "truth.json", out / "flight.csv", free_name(out, "flight", ".mcap")
    t_start = time.monotonic()
    deadline = t_start + args.timeout
    sim_common = ["--scenario", args.scenario, "--seed", str(args.seed)]

    prep = spawn("simulate-truth", ["rssiloc", "simulate", *sim_common, "--truth", str(truth_path),
                                    "--csv", str(csv_path), "--truth-only", "--no-multicast-scouting"], logs)
    if prep.wait(60) != 0:
        raise RuntimeError(f"simulator failed:\n{prep.log()}")
    truth = json.loads(truth_path.read_text())
    beacon = truth["beacon"]
    targets = {t["channel"]: t for t in truth["transmitters"]}
    expected_readings = readings_per_channel(csv_path)

    udp_port = free_port(socket.SOCK_DGRAM)
    bus = LocalBus.start_router(logs)
    collector = EstimateCollector()
    try:
        bus.session.declare_subscriber(keys.estimate_all(), collector.on_sample)
        start_services(bus, args, mcap_path, beacon, udp_port)
        log.info("all services ready after %.1f s; flying %s at %gx", time.monotonic() - t_start,
                 args.scenario, args.speed)
        fly(bus, args, sim_common, udp_port, deadline)
        expected = {(site, ch, m): (expected_readings[ch] // EVERY) * EVERY
                    for site, methods in SITES for m in methods for ch in targets if expected_readings[ch] >= EVERY}
        complete = collector.wait_for(expected, min(deadline, time.monotonic() + 30.0))
        if not complete:
            log.warning("not every estimate reached its expected sample count: %s",
                        {k: v.n_samples for k, v in collector.latest.items()})
    finally:
        bus.close()

    rows = result_rows(collector, targets)
    counts = mcap_summary(mcap_path) if mcap_path.exists() else Counter()
    return DemoResult(rows, mcap_path, counts, truth, sum(expected_readings[c] for c in targets),
                      time.monotonic() - t_start, complete)


def start_services(bus: LocalBus, args: argparse.Namespace, mcap_path: Path, beacon: dict[str, Any],
                   udp_port: int) -> None:
    """The recorder, an estimator per site and ingest (and, with --view-port, the view), each waited for alive."""
    recorder = bus.start("recorder", "rssiloc", "recorder", "--out", str(mcap_path))
    beacon_arg = f"{beacon['channel']},{beacon['lat']},{beacon['lon']},{beacon.get('height_m', 0.0)}"
    for site, methods in SITES:
        bus.start(f"estimator-{site}", "rssiloc", "estimator", "--site", site, "--method", ",".join(methods),
                  "--every", str(EVERY), "--beacon", beacon_arg, "--instance", site)
    bus.start("ingest", "rssiloc", "ingest", "--mavlink", f"udpin:127.0.0.1:{udp_port}")
    bus.wait_alive("recorder", proc=recorder)
    bus.wait_alive("estimator", count=len(SITES))
    bus.wait_alive("ingest")
    if getattr(args, "view_port", 0):
        bus.wait_alive("view", proc=bus.start("view", "rssiloc", "view", "--port", str(args.view_port)))
        print(f"live view: in a browser, http://127.0.0.1:{args.view_port}/ ; in Foxglove or Lichtblick, Open "
              f"connection -> Foxglove WebSocket -> ws://127.0.0.1:{args.view_port} (layout: "
              f"deploy/foxglove-layout.json)", flush=True)


def fly(bus: LocalBus, args: argparse.Namespace, sim_common: list[str], udp_port: int, deadline: float) -> None:
    """The simulator's flight, its MAVLink to ingest, until it ends (by `deadline`, time.monotonic() s)."""
    sim = bus.start("simulator", "rssiloc", "simulate", *sim_common, "--speed", str(args.speed),
                    "--mavlink", f"udpout:127.0.0.1:{udp_port}")
    try:
        code = sim.wait(max(1.0, deadline - time.monotonic()))
    except subprocess.TimeoutExpired:
        raise RuntimeError("timed out while flying") from None
    if code != 0:
        raise RuntimeError(f"simulator failed:\n{sim.log()}")


def result_rows(collector: EstimateCollector, targets: dict[int, dict[str, Any]]) -> list[dict[str, Any]]:
    """A row per latest (site, channel, method) estimate of a simulated target, with its error to the truth (m)."""
    rows = []
    for (site, ch, _method), est in sorted(collector.latest.items()):
        tx = targets.get(ch)
        if tx is None:
            continue
        err = float(haversine_m(est.lat, est.lon, tx["lat"], tx["lon"]))
        rows.append({"site": site, "method": est.method, "channel": ch, "lat": est.lat, "lon": est.lon,
                     "error_m": err, "radius95_m": est.radius95_m, "n_samples": est.n_samples,
                     "iteration": est.iteration})
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.out_dir.exists() and not args.out_dir.is_dir():
        parser.error(f"--out-dir {args.out_dir} is not a directory")
    setup_logging(args.log_level)
    if args.closed_loop:
        from rssiloc.services.planner.closed_loop_demo import run_closed_loop

        args.speed = CLOSED_LOOP_SPEED if args.speed is None else args.speed
        return run_closed_loop(args)
    args.speed = PIPELINE_SPEED if args.speed is None else args.speed
    try:
        result = run_pipeline(args)
    except (RuntimeError, TimeoutError) as exc:
        print(f"rssiloc demo failed: {exc}", file=sys.stderr)
        return 1
    print(f"\nrssiloc demo: scenario {args.scenario!r}, seed {args.seed}, {result.target_readings} target readings, "
          f"{result.seconds:.1f} s\n")
    print(format_table(result.rows) if result.rows else "no estimates were received")
    counts = result.mcap_counts
    print(f"\nMCAP: {result.mcap_path} ({sum(counts.values())} messages: "
          + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())) + ")")
    print(f"files: {args.out_dir.resolve()} (truth.json, flight.csv, logs/)")
    print(f"Foxglove: open {result.mcap_path} (Map panel: the /map/... topics; layout deploy/foxglove-layout.json); "
          "live: rssiloc demo --view-port 8765 --speed 5, or `rssiloc view` on any bus, then ws://127.0.0.1:8765 "
          "(a browser: http://127.0.0.1:8765/)")
    return 0 if result.rows and counts and result.complete else 1


if __name__ == "__main__":
    sys.exit(main())

"""`rssiloc demo --closed-loop`: the afar search flown twice by real processes on this machine, then a comparison.

Entry: `run_closed_loop(args)` (exit 3 when the figures are not valid).
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import socket
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Estimate, GuidancePlan
from rssiloc.schemas.validation import MessageError, decode
from rssiloc.services.runtime.bus.processes import LocalBus, free_port, spawn
from rssiloc.services.runtime.geo.frame import haversine_m
from rssiloc.services.simulator.scenarios import fence_geojson

log = logging.getLogger("rssiloc.demo")
SCENARIO = "afar"  # the default; --scenario afar-twin flies it in the environment measured at AERPAW
SCENARIOS = ("afar", "afar-twin")
EVERY = 5  # samples per estimate: the planner plans on a fresh posterior every 5 s
GUIDED_AFTER_S = 20.0
MARKS_S = (180.0, 600.0)
FOUND_R_M = 20.0
VEHICLE = "v1"


@dataclass
class Collected:
    """What one flight put on the bus: every estimate of the target channels and every plan, in arrival order."""

    estimates: list[Estimate] = field(default_factory=list)
    plans: list[GuidancePlan] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_estimate(self, sample: zenoh.Sample) -> None:
        try:
            est = decode(Estimate, sample.payload.to_bytes())
        except MessageError:
            return
        with self.lock:
            self.estimates.append(est)

    def on_plan(self, sample: zenoh.Sample) -> None:
        try:
            plan = decode(GuidancePlan, sample.payload.to_bytes())
        except MessageError:
            return
        with self.lock:
            self.plans.append(plan)


@dataclass
class FlightResult:
    label: str
    errors: dict[float, tuple[float, float]]  # mark s -> (error m, radius95 m) of the newest estimate then
    declared_found_s: float | None
    verified_found_s: float | None
    commands: int
    mcap: Path
    stale_plans: int = 0  # plans the planner published stale for an estimate too old: the estimator fell behind
    stale_reason: str = ""


def _fly(label: str, args: argparse.Namespace, out: Path, closed: bool, truth: dict[str, Any]) -> FlightResult:
    logs = out / f"logs-{label}"
    mcap = out / f"{label}.mcap"
    i = 0
    while mcap.exists():  # a recording is never overwritten
        i += 1
        mcap = out / f"{label}-{i}.mcap"
    fence = out / "afar-fence.geojson"
    udp = free_port(socket.SOCK_DGRAM)
    got = Collected()
    bus = LocalBus.start_router(logs)
    t_start = time.monotonic()
    try:
        bus.session.declare_subscriber(keys.estimate_all(), got.on_estimate)
        bus.session.declare_subscriber(keys.guidance_plan(VEHICLE), got.on_plan)
        rec = bus.start("recorder", "rssiloc", "recorder", "--out", str(mcap), "--fence", str(fence))
        b = truth["beacon"]  # the first loiter's beacon, as `rssiloc report` takes it from the recorded truth
        bus.start("estimator", "rssiloc", "estimator", "--site", "onboard", "--method", "ml", "--every", str(EVERY),
                  "--beacon", f"{b['channel']},{b['lat']},{b['lon']},{b['height_m']}", "--instance", "onboard")
        ingest = ["--mavlink", f"udpin:127.0.0.1:{udp}"]
        key = out / "command.key"  # the planner signs its commands, ingest takes only those (a fresh key per run)
        if closed:  # ingest enforces the planner's own fence and band on every command
            key.write_bytes(os.urandom(32))
            ingest += ["--accept-commands", "--fence", str(fence), "--alt-min-m", "40", "--alt-max-m", "40",
                       "--command-key", str(key)]
        bus.start("ingest", "rssiloc", "ingest", *ingest)
        bus.wait_alive("recorder", proc=rec)
        bus.wait_alive("estimator")
        bus.wait_alive("ingest")
        if closed:
            bus.start("planner", "rssiloc", "planner", "--vehicle", VEHICLE, "--fence", str(fence), "--airframe",
                      "multirotor", "--alt-m", "40", "--engage", "--estimate-site", "onboard", "--after-found",
                      "refine", "--command-key", str(key))
            bus.wait_alive("planner")
        sim = ["--scenario", args.scenario, "--seed", str(args.seed), "--speed", str(args.speed),
               "--mavlink", f"udpout:127.0.0.1:{udp}"]
        if closed:
            sim += ["--accept-commands", "--guided-after", str(GUIDED_AFTER_S)]
        log.info("%s: services ready after %.1f s; flying %s seed %d at %gx", label, time.monotonic() - t_start,
                 args.scenario, args.seed, args.speed)
        proc = bus.start("simulator", "rssiloc", "simulate", *sim)
        try:
            code = proc.wait(max(1.0, args.timeout - (time.monotonic() - t_start)))
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"{label}: timed out while flying") from None
        if code != 0:
            raise RuntimeError(f"{label}: simulator failed:\n{proc.log()}")
        time.sleep(min(3.0, 30.0 / args.speed + 0.5))  # the last estimates and plans in flight on the bus
    finally:
        bus.close()
    return _score(label, got, truth, mcap)


def _score(label: str, got: Collected, truth: dict[str, Any], mcap: Path) -> FlightResult:
    t0 = int(truth["t0_ns"])
    txs = [t for t in truth["transmitters"] if t.get("role") == "target"]
    tx = txs[0]
    hist = sorted(((e.t_ns - t0) / 1e9, float(haversine_m(e.lat, e.lon, tx["lat"], tx["lon"])),
                   e.radius95_m if e.radius95_m is not None else math.inf)
                  for e in got.estimates if e.channel == tx["channel"] and e.method == "ml")
    errors = {}
    for m in MARKS_S:
        before = [h for h in hist if h[0] <= m]
        errors[m] = (before[-1][1], before[-1][2]) if before else (math.inf, math.inf)
    verified = next((t for t, err, r in hist if r <= FOUND_R_M and err <= FOUND_R_M), None)
    declared = next(((p.t_ns - t0) / 1e9 for p in got.plans if tx["channel"] in p.found), None)
    commands = max((p.commands_sent for p in got.plans), default=0)
    lagged = [p for p in got.plans if p.state == "stale" and "estimate" in (p.reason or "")]
    return FlightResult(label, errors, declared, verified, commands, mcap, len(lagged),
                        lagged[-1].reason or "" if lagged else "")


def run_closed_loop(args: argparse.Namespace) -> int:
    """Fly the closed loop and the lawnmower (module docstring), print the comparison; 0 when both flew and the
    planner always had fresh estimates, 3 when the estimator fell behind the clock (the figures are then not the
    strategy's), 1 on a failure."""
    args = argparse.Namespace(**{**vars(args), "scenario": args.scenario if args.scenario in SCENARIOS else SCENARIO})
    out = args.out_dir.resolve()
    out.mkdir(parents=True, exist_ok=True)
    (out / "afar-fence.geojson").write_text(json.dumps(fence_geojson(args.scenario, args.seed)))
    truth_path = out / f"truth-{args.seed}.json"
    prep = spawn("simulate-truth", ["rssiloc", "simulate", "--scenario", args.scenario, "--seed", str(args.seed),
                                    "--truth", str(truth_path), "--truth-only", "--no-multicast-scouting"],
                 out / "logs")
    if prep.wait(120) != 0:
        print(f"rssiloc demo --closed-loop failed: simulator:\n{prep.log()}")
        return 1
    truth = json.loads(truth_path.read_text())
    try:
        results = [_fly("closed-loop", args, out, True, truth), _fly("lawnmower", args, out, False, truth)]
    except (RuntimeError, TimeoutError) as exc:
        print(f"rssiloc demo --closed-loop failed: {exc}")
        return 1
    print(f"\nrssiloc demo --closed-loop: scenario {args.scenario!r} (multirotor, 10 min), seed {args.seed}, "
          f"{args.speed:g}x; times from the flight's start\n")
    head = (f"{'flight':<12} {'err 3 min m':>11} {'r95 3 min':>9} {'err 10 min m':>12} {'r95 10 min':>10} "
            f"{'found (plan) s':>14} {'verified found s':>16} {'commands':>8}")
    print(head)
    print("-" * len(head))

    def f(v: float | None) -> str:
        return "-" if v is None or math.isinf(v) else f"{v:.0f}"

    for r in results:
        (e3, r3), (e10, r10) = r.errors[180.0], r.errors[600.0]
        print(f"{r.label:<12} {f(e3):>11} {f(r3):>9} {f(e10):>12} {f(r10):>10} {f(r.declared_found_s):>14} "
              f"{f(r.verified_found_s):>16} {r.commands:>8}")
    print("\nMCAP: " + ", ".join(str(r.mcap) for r in results))
    print(f"the same estimates from a recording (replay = live): rssiloc report {results[0].mcap} --method ml "
          f"--every {EVERY}")
    lagged = [r for r in results if r.stale_plans]
    if lagged:
        r = lagged[0]
        print(f"\nrssiloc demo --closed-loop: NOT a valid comparison: the estimator fell behind the {args.speed:g}x "
              f"flight ({r.label}: {r.stale_plans} stale plans, last: {r.stale_reason}); the planner flew blind. "
              f"Rerun slower, e.g. --speed {max(1.0, args.speed / 4):g}")
        return 3
    return 0

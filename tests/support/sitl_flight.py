"""One search flown by ArduPilot SITL with rssiloc's services around it, as in the field (docs/planner.md: "Flying
ArduPilot SITL"): SITL's SERIAL1 over UDP to `rssiloc ingest`, `rssiloc simulate --follow` as the radio world on
SERIAL2 (its RSSI_SCAN to the same ingest port), the estimator (ml, onboard), and either `rssiloc planner --engage`
(strategy "info" or "survey", ingest --accept-commands) or the scenario's own lawnmower uploaded as a mission and
flown in AUTO ("lawnmower", ingest never commanding). The pilot (sitl_pilot.py) arms, takes off in GUIDED, then hands
over; at the end it switches to LOITER. Shared by tests/integration/test_sitl_closed_loop.py and bench/bench_sitl.py."""

from __future__ import annotations

import json
import os
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rssiloc.schemas import keys
from rssiloc.schemas.messages import (
    AutopilotState,
    Estimate,
    GuidanceAck,
    GuidanceCommand,
    GuidancePlan,
    RssiSample,
    SimTruth,
)
from rssiloc.services.runtime.bus.processes import free_port
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.geo.fence_items import FenceItem
from rssiloc.services.runtime.geo.fence_upload import FenceLink
from rssiloc.services.simulator.plan import Waypoint
from rssiloc.services.simulator.scenarios import build, fence_geojson
from tests.harness import LocalBus, Waiter
from tests.support.sitl import sitl
from tests.support.sitl_pilot import Pilot

V = "v1"
NS = 10**9
SETUP = {"afar": ("arducopter", "multirotor", 40.0), "gtu-sim": ("arduplane", "fixed-wing", 100.0)}
MAV_CMD_NAV_WAYPOINT = 16
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3


@dataclass
class SitlFlight:
    strategy: str
    seed: int
    world: str | None
    scenario: str = "afar"
    airborne_ns: int = 0  # source time of the first sample at >= 90% of the search altitude
    liftoff_ns: int = 0  # ... and of the first sample 1 m above home (our simulator's marks count from about here)
    loiter_ns: int | None = None  # the first AutopilotState in LOITER after the pilot's switch
    truth: SimTruth | None = None
    estimates: list[Estimate] = field(default_factory=list)  # ml, every channel
    commands: list[GuidanceCommand] = field(default_factory=list)
    acks: list[GuidanceAck] = field(default_factory=list)
    plans: list[GuidancePlan] = field(default_factory=list)
    samples: int = 0
    track: list[tuple[int, float, float, float]] = field(default_factory=list)  # (t_ns, lat, lon, rel alt m) per scan
    fence_status: Any = None  # ArduPilot's last FENCE_STATUS (None: none sent, the fence is off)
    logs: dict[str, str] = field(default_factory=dict)
    wall_s: float = 0.0


def survey_mission(scenario: Any, alt_m: float) -> list[FenceItem]:
    """The scenario's survey legs as an ArduPilot mission: item 0 home (ArduPilot overwrites it), then one
    NAV_WAYPOINT per waypoint at alt_m above home."""
    from rssiloc.services.runtime.geo.frame import LocalFrame

    frame = LocalFrame(scenario.home[0], scenario.home[1])
    pts = [(leg.x, leg.y) for leg in scenario.plan.survey if isinstance(leg, Waypoint)]
    lat, lon = frame.to_geodetic([p[0] for p in pts], [p[1] for p in pts])
    home = FenceItem(MAV_CMD_NAV_WAYPOINT, 0, round(scenario.home[0] * 1e7), round(scenario.home[1] * 1e7), 0.0,
                     MAV_FRAME_GLOBAL_RELATIVE_ALT)
    return [home, *(FenceItem(MAV_CMD_NAV_WAYPOINT, 0, round(a * 1e7), round(o * 1e7), alt_m,
                              MAV_FRAME_GLOBAL_RELATIVE_ALT) for a, o in zip(lat, lon, strict=True))]


def fly_sitl(bus: LocalBus, tmp: Path, strategy: str = "info", seed: int = 0, world: str | None = None,
             budget_s: float = 300.0, speedup: float = 5.0, wall_limit_s: float = 600.0,
             scenario: str = "afar") -> SitlFlight:
    """Fly `budget_s` of source time after take-off (module docstring) on `scenario`'s box (SETUP: afar on
    ArduCopter, gtu-sim on ArduPlane); AssertionError with the logs when a piece does not come up."""
    t_wall = time.monotonic()
    vehicle, airframe, alt_m = SETUP[scenario]
    sc = build(scenario, seed, world)
    rec = SitlFlight(strategy, seed, world, scenario)
    channels = ",".join(str(link.channel) for link in sc.targets)
    fence_path = tmp / "fence.geojson"
    fence_path.write_text(json.dumps(fence_geojson(sc)))
    port = free_port(socket.SOCK_DGRAM)
    me = Bus(bus.session)
    plans, commands, acks, truth, estimates, samples, states = (Waiter() for _ in range(7))
    me.subscribe(keys.guidance_plan(V), GuidancePlan, plans, history=False)
    me.subscribe(keys.guidance_command(V), GuidanceCommand, commands)
    me.subscribe(keys.guidance_ack(V), GuidanceAck, acks)
    me.subscribe(keys.truth(V), SimTruth, truth)
    me.subscribe(keys.estimate_all(V, "onboard"), Estimate, estimates)
    me.subscribe(keys.rssi_all(V), RssiSample, samples)
    me.subscribe(keys.autopilot(V), AutopilotState, states)
    key_file = tmp / "command.key"
    key_file.write_bytes(os.urandom(32))
    home = f"{sc.home[0]},{sc.home[1]},{sc.home[2]},0"
    planned = strategy != "lawnmower"
    procs: dict[str, Any] = {}
    with sitl(tmp / "sitl", vehicle, home=home, serial1=f"udpclient:127.0.0.1:{port}", speedup=speedup) as ap:
        pilot = Pilot(ap.port, plane=vehicle == "arduplane")  # SITL runs once SERIAL0 has a client
        try:
            commanding = ["--accept-commands", "--fence", str(fence_path), "--alt-min-m", str(alt_m),
                          "--alt-max-m", str(alt_m), "--airframe", airframe, "--command-key",
                          str(key_file)] if planned else []
            procs["ingest"] = bus.start("ingest", "rssiloc.services.ingest", "--mavlink", f"udpin:127.0.0.1:{port}",
                                        *commanding)
            procs["simulator"] = bus.start(
                "simulator", "rssiloc.services.simulator", "--scenario", scenario, "--seed", str(seed),
                *(["--world", world] if world else []), "--follow", f"tcp:127.0.0.1:{ap.serial2}",
                "--follow-out", f"udpout:127.0.0.1:{port}", "--truth", str(tmp / "truth.json"))
            procs["estimator"] = bus.start("estimator", "rssiloc.services.estimator", "--site", "onboard",
                                           "--vehicle", V, "--every", "5", "--channels", channels)
            if planned:
                procs["planner"] = bus.start(
                    "planner", "rssiloc.services.planner", "--vehicle", V, "--fence", str(fence_path), "--airframe",
                    airframe, "--alt-m", str(alt_m), "--engage", "--command-key", str(key_file),
                    "--time-budget-s", str(budget_s), "--strategy", strategy)
            for name in procs:
                bus.wait_alive(name, proc=procs[name])
            if not planned:
                FenceLink(pilot.m, *pilot.target).upload(survey_mission(sc, alt_m), mission_type=0)
            pilot.arm_and_take_off(alt_m)
            if not planned:
                pilot.set_mode("AUTO")

            def airborne() -> int | None:
                with samples.cond:
                    return next((s.t_ns for _k, s in samples.items if s.rel_alt_m >= 0.9 * alt_m), None)

            def newest_ns() -> int:
                with samples.cond:
                    return samples.items[-1][1].t_ns if samples.items else 0

            end = time.monotonic() + wall_limit_s
            while (airborne() is None or newest_ns() < (airborne() or 0) + int(budget_s * NS)) \
                    and time.monotonic() < end:
                pilot.pump(0.1)
            assert airborne() is not None, f"never airborne with samples\n{procs['simulator'].log()[-2000:]}"
            rec.airborne_ns = int(airborne() or 0)
            with samples.cond:
                rec.liftoff_ns = next((s.t_ns for _k, s in samples.items if s.rel_alt_m >= 1.0), rec.airborne_ns)
            pilot.set_mode("LOITER")
            for _ in range(30):  # 3 s of wall: time for a stray command to show
                pilot.pump(0.1)
            rec.loiter_ns = next((s.t_ns for _k, s in states.items if s.mode == "LOITER"), None)
            rec.fence_status = pilot.last.get("FENCE_STATUS")
            for name in ("planner", "ingest"):
                if name in procs:
                    assert procs[name].stop() == 0, procs[name].log()[-3000:]
        finally:
            rec.logs = {name: p.log() for name, p in procs.items()}
            pilot.close()
    rec.truth = truth.items[-1][1] if truth.items else None
    with commands.cond, acks.cond, estimates.cond, plans.cond:
        rec.commands = [c for _k, c in commands.items]
        rec.acks = [a for _k, a in acks.items]
        rec.estimates = [e for _k, e in estimates.items if e.method == "ml"]
        rec.plans = [p for _k, p in plans.items]
    rec.samples = len(samples.items)
    with samples.cond:  # one row per scan: the position is the same on every channel of it
        rec.track = sorted({(s.t_ns, s.lat, s.lon, s.rel_alt_m) for _k, s in samples.items})
    rec.wall_s = time.monotonic() - t_wall
    return rec

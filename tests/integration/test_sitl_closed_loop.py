"""The closed loop against a real ArduPilot (issue 25 items 2-4): ArduCopter SITL flies; `rssiloc simulate --follow`
is the radio world around it (afar, seed 0, on SITL's SERIAL2); `rssiloc ingest --accept-commands` on SERIAL1 over
UDP (where the radio world's RSSI_SCAN also arrives: ArduPilot would drop the unknown message id); the estimator and
`rssiloc planner --engage` as in the field. The pilot (tests/support/sitl_pilot.py, a ground station on SERIAL0)
arms, switches to GUIDED and takes off; then the planner flies. Checked: every go-to ArduPilot received was
acknowledged as accepted, ArduPilot reported no fence breach, every command lay inside the fence, the estimator
estimated, and after the pilot's switch to LOITER no command follows later than 1 s of source time. Skips without
the SITL binary."""

from __future__ import annotations

import json
import math
import os
import socket
import time
from pathlib import Path

import pytest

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
from rssiloc.services.runtime.bus import Bus
from rssiloc.services.runtime.fence import load_fence
from rssiloc.services.runtime.geo import geodesic_distance_m
from rssiloc.services.simulator.scenarios import build, fence_geojson
from tests.harness import LocalBus, Waiter, free_port
from tests.support.sitl import sitl
from tests.support.sitl_pilot import Pilot

pytestmark = [pytest.mark.integration, pytest.mark.timeout(420)]
V = "v1"
SEED = 0
NS = 10**9
ALT_M = 40.0
BUDGET_S = 300.0  # source seconds of search: 60 s of wall time at SITL's speed-up 5
MODE_STOP_S = 1.0


def test_planner_flies_arducopter_sitl(bus: LocalBus, tmp_path: Path) -> None:
    sc = build("afar", SEED)
    fence_path = tmp_path / "afar.geojson"
    fence_path.write_text(json.dumps(fence_geojson(sc)))
    fence = load_fence(fence_path)
    port = free_port(socket.SOCK_DGRAM)
    home = f"{sc.home[0]},{sc.home[1]},{sc.home[2]},0"
    me = Bus(bus.session)
    plans, commands, acks, truth, estimates, samples, states = (Waiter() for _ in range(7))
    me.subscribe(keys.guidance_plan(V), GuidancePlan, plans, history=False)
    me.subscribe(keys.guidance_command(V), GuidanceCommand, commands)
    me.subscribe(keys.guidance_ack(V), GuidanceAck, acks)
    me.subscribe(keys.truth(V), SimTruth, truth)
    me.subscribe(keys.estimate_all(V, "onboard"), Estimate, estimates)
    me.subscribe(keys.rssi_all(), RssiSample, samples)
    me.subscribe(keys.autopilot(V), AutopilotState, states)
    key_file = tmp_path / "command.key"
    key_file.write_bytes(os.urandom(32))

    with sitl(tmp_path / "sitl", home=home, serial1=f"udpclient:127.0.0.1:{port}") as ap:
        pilot = Pilot(ap.port)  # SITL runs once SERIAL0 has a client
        try:
            ingest = bus.start("ingest", "rssiloc.services.ingest", "--mavlink", f"udpin:127.0.0.1:{port}",
                               "--accept-commands", "--fence", str(fence_path), "--alt-min-m", str(ALT_M),
                               "--alt-max-m", str(ALT_M), "--command-key", str(key_file))
            world = bus.start("simulator", "rssiloc.services.simulator", "--scenario", "afar", "--seed", str(SEED),
                              "--follow", f"tcp:127.0.0.1:{ap.serial2}", "--follow-out", f"udpout:127.0.0.1:{port}",
                              "--truth", str(tmp_path / "truth.json"))
            bus.start("estimator", "rssiloc.services.estimator", "--site", "onboard", "--vehicle", V, "--every", "5",
                      "--channels", "0")
            planner = bus.start("planner", "rssiloc.services.planner", "--vehicle", V, "--fence", str(fence_path),
                                "--airframe", "multirotor", "--alt-m", str(ALT_M), "--engage", "--command-key",
                                str(key_file), "--time-budget-s", str(BUDGET_S))
            for name in ("ingest", "simulator", "estimator", "planner"):
                bus.wait_alive(name)
            pilot.arm_and_take_off(ALT_M)
            assert samples.wait(lambda: len(samples.items) >= 5, 60), f"no RSSI from the radio world\n{world.log()}"

            def searched() -> bool:
                return any(p.state == "done" for _k, p in plans.items)

            end = time.monotonic() + 240  # wall bound on a 60 s search; the pilot keeps its link alive meanwhile
            while not searched() and time.monotonic() < end:
                pilot.pump(0.1)
            assert searched(), (f"no hand-back: {[(p.state, p.reason) for _k, p in plans.items[-5:]]}\n"
                                f"{planner.log()[-3000:]}\n{ingest.log()[-2000:]}")
            pilot.set_mode("LOITER")
            for _ in range(30):  # 3 s of wall, 15 s of source time: time for a stray command to show
                pilot.pump(0.1)
            loiter = next((s for _k, s in states.items if s.mode == "LOITER"), None)
            assert loiter is not None, [s.mode for _k, s in states.items[-5:]]
            assert planner.stop() == 0
            assert ingest.stop() == 0
        finally:
            pilot.close()
        fence_status = pilot.last.get("FENCE_STATUS")

    assert truth.items, "the radio world published no truth"
    target = next(t for t in truth.items[-1][1].transmitters if t.role == "target")
    with commands.cond, acks.cond:
        cmds = [c for _k, c in commands.items]
        results = [(a.result, a.detail) for _k, a in acks.items]
    assert len(cmds) >= 3, (len(cmds), planner.log()[-3000:])
    refused = [r for r in results if r[0] != "accepted"]
    assert refused == [], refused  # ArduPilot accepted every go-to it was sent (a refusal carries its reason)
    assert all(fence.contains_point(c.lat, c.lon, 0.0) for c in cmds)
    assert fence_status is None or int(fence_status.breach_status) == 0, fence_status
    assert all(c.t_ns <= loiter.t_ns + int(MODE_STOP_S * NS) for c in cmds), "a command after the switch to LOITER"
    ml = [e for _k, e in estimates.items if e.channel == target.channel and e.method == "ml"]
    assert ml, "no ml estimate"
    error_m = float(geodesic_distance_m(ml[-1].lat, ml[-1].lon, target.lat, target.lon))
    done = next(p for _k, p in plans.items if p.state == "done")
    t0 = truth.items[-1][1].t_ns
    print(f"SITL closed loop: {len(cmds)} commands, all accepted; ml error {error_m:.1f} m "
          f"(95% radius {ml[-1].radius95_m:.1f} m); {len(samples.items)} RSSI samples; done at "
          f"{(done.t_ns - t0) / NS:.0f} s ({done.reason}, found {done.found}); errors on the way "
          f"{[round(float(geodesic_distance_m(e.lat, e.lon, target.lat, target.lon))) for e in ml[::5]]}")
    # how close it gets varies run to run against the real flight code (22, 44, 66 and 225 m in four runs here: the
    # planner's weakness this issue names); bench_search --autopilot measures it. The loop must close and converge
    # on the bus: estimates that move, a finite region
    assert len({(round(e.lat, 5), round(e.lon, 5)) for e in ml}) >= 3 and math.isfinite(ml[-1].radius95_m or math.inf)

"""The closed loop end to end, every piece a real process on a loopback router: `rssiloc simulate` (afar, the
multirotor, ArduCopter's HEARTBEAT, the pilot switching to GUIDED 20 s after take-off) <-MAVLink over UDP-> `rssiloc
ingest --accept-commands` -> `rssiloc estimator --site onboard` (ml) -> `rssiloc planner --engage` -> commands back
through ingest to the simulated autopilot. Inside a 5-minute search budget the loop must close and converge: the ml
estimate the planner holds over at its hand-back within MAX_ERROR_M of the truth (and, if the planner declared the
channel found, the truth inside the found radius at that moment); then one hold command and nothing more."""

from __future__ import annotations

import json
import os
import socket
from pathlib import Path

import pytest

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Estimate, GuidanceAck, GuidanceCommand, GuidancePlan, SimTruth
from rssiloc.services.ingest.gate import REASONS
from rssiloc.services.runtime.airframes import MULTIROTOR
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.fleet import command_auth
from rssiloc.services.runtime.geo.fence import load_fence
from rssiloc.services.runtime.geo.frame import geodesic_distance_m
from rssiloc.services.runtime.mavlink.signing_key import load_key
from rssiloc.services.simulator.scenarios import fence_geojson
from tests.harness import LocalBus, Waiter, free_port

V = "v1"  # ingest's name for the simulator's MAVLink system 1
NS = 1_000_000_000
SEED = 0
SPEED = 10.0  # the 5-minute search in 30 s of wall time; source time is what every decision uses
FOUND_RADIUS_M = 20.0
GUIDED_AFTER_S = 20.0
BUDGET_S = 300.0  # half the afar flight: enough for the loop to converge, half the wall time
# the loop converges: the box's centre is 168 m from seed 0's transmitter (14 m outside the box); the method's
# figures (median, p90, time to found over 50 seeds) are bench_search's, not this test's. Live, the estimates reach
# the planner a little later in source time than in the bench (compute at 10x), so one flight varies run to run
# with the machine's load (14-82 m here at 300 s; 4 m in-process): this bound says the loop converged (the box is
# 300 m wide), not how well
MAX_ERROR_M = 120.0
RETARGET_SLACK_M = 15.0  # the hold point vs the estimate it holds over: the newer estimate of the same step

@pytest.mark.integration
@pytest.mark.timeout(300)
def test_closed_loop_converges_inside_the_flight(bus: LocalBus, tmp_path: Path) -> None:
    fence_path = tmp_path / "afar.geojson"
    fence_path.write_text(json.dumps(fence_geojson("afar", SEED)))
    fence = load_fence(fence_path)
    me = Bus(bus.session)
    plans, commands, acks, truth, estimates = Waiter(), Waiter(), Waiter(), Waiter(), Waiter()
    me.subscribe(keys.guidance_plan(V), GuidancePlan, plans, history=False)
    me.subscribe(keys.guidance_command(V), GuidanceCommand, commands)
    me.subscribe(keys.guidance_ack(V), GuidanceAck, acks)
    me.subscribe(keys.truth(V), SimTruth, truth)
    me.subscribe(keys.estimate_all(V, "onboard"), Estimate, estimates)

    port = free_port(socket.SOCK_DGRAM)
    # the operator's channel list: the target's (afar's channel 7 is a reference beacon, not searched)
    bus.start("estimator", "rssiloc.services.estimator", "--site", "onboard", "--vehicle", V, "--every", "5",
              "--channels", "0")
    # ingest checks every command against the planner's own fence and band, signed with the key they share (issue
    # 24): it refuses none of them
    key_file = tmp_path / "command.key"
    key_file.write_bytes(os.urandom(32))
    bus.start("ingest", "rssiloc.services.ingest", "--mavlink", f"udpin:127.0.0.1:{port}", "--accept-commands",
              "--fence", str(fence_path), "--alt-min-m", "40", "--alt-max-m", "40", "--command-key", str(key_file))
    planner = bus.start("planner", "rssiloc.services.planner", "--vehicle", V, "--fence", str(fence_path),
                        "--airframe", "multirotor", "--alt-m", "40", "--engage", "--command-key", str(key_file),
                        "--found-radius-m", str(FOUND_RADIUS_M), "--time-budget-s", str(BUDGET_S))
    for name in ("estimator", "ingest", "planner"):
        bus.wait_alive(name)
    sim = bus.start("simulator", "rssiloc.services.simulator", "--scenario", "afar", "--seed", str(SEED),
                    "--guided-after", str(GUIDED_AFTER_S), "--speed", str(SPEED), "--duration", str(BUDGET_S + 40),
                    "--mavlink", f"udpout:127.0.0.1:{port}")

    def finished() -> bool:
        return any(p.state == "done" for _k, p in plans.items) or not sim.running()

    assert plans.wait(finished, 120) and finished(), (
        f"no hand-back; last plans {[(p.state, p.reason, p.found) for _k, p in plans.items[-5:]]}\n"
        f"{planner.log()[-4000:]}\n{sim.log()[-2000:]}")
    assert truth.wait(lambda: bool(truth.items), 30)
    sim_truth = truth.items[-1][1]
    target = next(t for t in sim_truth.transmitters if t.role == "target")
    with plans.cond:
        all_plans = [p for _k, p in plans.items]
    dones = [p for p in all_plans if p.state == "done"]
    assert dones, f"the flight ended before the hand-back: {all_plans[-3:]}\n{planner.log()[-3000:]}"
    done = dones[0]
    assert done.waypoints, done  # the hold point
    with estimates.cond:
        ests = [e for _k, e in estimates.items if e.channel == target.channel and e.method == "ml"]

    def error_at(t_ns: int) -> tuple[Estimate, float]:
        e = [e for e in ests if e.t_ns <= t_ns][-1]
        return e, float(geodesic_distance_m(e.lat, e.lon, target.lat, target.lon))

    est, error_m = error_at(done.t_ns)
    hold = done.waypoints[0]
    hold_m = float(geodesic_distance_m(hold.lat, hold.lon, target.lat, target.lon))
    print(f"closed loop: done at {(done.t_ns - sim_truth.t_ns) / NS:.0f} s of source time ({done.reason}); ml's "
          f"error {error_m:.1f} m, 95% radius {est.radius95_m:.1f} m; the hold point {hold_m:.1f} m from the "
          f"transmitter; {len(commands.items)} commands; found {done.found}")
    assert error_m <= MAX_ERROR_M, (est, error_m)  # the newest estimate on the bus by then
    # it holds over the newest estimate, unless that lies outside the fence by the airframe's margin (seed 0's
    # transmitter is 14 m outside the box): then where the aircraft is, which may be anywhere in the box
    held_over_it = float(geodesic_distance_m(hold.lat, hold.lon, est.lat, est.lon)) <= RETARGET_SLACK_M
    assert held_over_it or not fence.contains_point(est.lat, est.lon, MULTIROTOR.fence_margin_m), (hold, est)
    assert hold_m <= MAX_ERROR_M or not held_over_it
    if target.channel in done.found:  # a declared found is a true one
        found_plan = next(p for p in all_plans if target.channel in p.found)
        found_est, found_err = error_at(found_plan.t_ns)
        assert found_err <= FOUND_RADIUS_M, (found_est, found_err)
    # the hand-back may wait out the command interval: a step or two after `done`
    assert commands.wait(lambda: any(c.t_ns >= done.t_ns for _k, c in commands.items), 15), "no hand-back command"
    assert planner.stop() == 0  # then nothing more can come: every command it published is below
    # commands flowed through ingest to the simulated ArduCopter and were accepted, only in GUIDED, inside the fence
    with commands.cond, acks.cond:
        cmds = [c for _k, c in commands.items]
        results = [a.result for _k, a in acks.items]
        gated = [a for _k, a in acks.items if a.result == "not-sent" and (a.detail or "").split(":")[0] in REASONS]
    assert gated == []  # ingest's gate, on the planner's own fence and band, refused none of its commands
    key = load_key(key_file)
    assert all(command_auth.verify(c, key) for c in cmds) and len({c.source for c in cmds}) == 1  # signed, one source
    assert len(cmds) >= 3 and results.count("accepted") >= 3, (len(cmds), results)
    assert "rejected" not in results, results  # the simulator refuses any go-to outside GUIDED, as ArduPilot does
    assert min(c.t_ns for c in cmds) >= sim_truth.t_ns + int(GUIDED_AFTER_S * NS)
    assert all(fence.contains_point(c.lat, c.lon, 5.0 - 0.01) for c in cmds)
    # the hand-back was the last command: after `done`, nothing more
    assert len([c for c in cmds if c.t_ns >= done.t_ns]) == 1

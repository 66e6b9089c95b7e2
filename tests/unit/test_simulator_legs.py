"""The simulator's inner shape: one guidance function per leg type (a new leg is one more), a
per-step record with named fields, the dialect's enum constants in the MAVLink, the truth typed to file and bus."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

import msgspec
import numpy as np
import pytest

from rssiloc.schemas.messages import SimTruth, TransmitterTruth
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from rssiloc.services.simulator import guidance
from rssiloc.services.simulator import plan as P
from rssiloc.services.simulator.api import simulate
from rssiloc.services.simulator.flight import STEP_DTYPE, Airframe, StepRecord, Trajectory, Wind, fly
from rssiloc.services.simulator.guidance import GUIDANCE, Aircraft, LegMemory, Situation, Target
from rssiloc.services.simulator.mavlink_out import identity
from rssiloc.services.simulator.truth import SimulationTruth

pytestmark = pytest.mark.timeout(60)


def test_every_leg_type_has_one_guidance_function() -> None:
    assert set(GUIDANCE) == {P.Takeoff, P.Waypoint, P.Loiter, P.Land, P.Guided, P.Hover}
    assert len(set(GUIDANCE.values())) == 6


def test_a_guidance_function_answers_point_altitude_speed_and_leaves_the_aircraft_alone() -> None:
    ac = Aircraft(x=0.0, y=0.0, h=100.0, v=20.0, psi=0.0, on_ground=False)
    before = dataclasses.replace(ac)
    mem = LegMemory()
    mem.begin(0.0, 0.0, 0.0)
    leg = P.Waypoint(0.0, 1000.0, 120.0, speed_mps=22.0)
    t = guidance.waypoint(leg, Situation(1.0, ac, Airframe(), 80.0, math.radians(35.0)), mem)
    assert isinstance(t, Target)
    assert (t.px, t.py, t.h_m, t.v_mps, t.mode, t.done) == (0.0, 80.0, 120.0, 22.0, guidance.MODE_AUTO, False)
    assert ac == before


@dataclasses.dataclass(frozen=True)
class Goto:
    """A GUIDED-style leg for the test: fly straight to (x, y) at alt_m, done within 40 m."""

    x: float
    y: float
    alt_m: float


def goto(leg: Goto, s: Situation, mem: LegMemory) -> Target:
    return Target(leg.x, leg.y, leg.alt_m, s.af.v_cruise, guidance.MODE_AUTO,
                  math.hypot(leg.x - s.ac.x, leg.y - s.ac.y) < 40.0)


def test_a_new_leg_type_is_one_more_guidance_function(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(GUIDANCE, Goto, goto)
    legs: tuple[Any, ...] = (Goto(1500.0, 900.0, 150.0),)
    plan = P.Plan(P.Takeoff(100.0, 0.0), P.Loiter(0.0, 600.0, 150.0, 100.0, 1.0, first=True), legs,
                  P.Land(0.0, 0.0, 0.0))
    tr = fly(plan, Airframe(), Wind(), np.random.default_rng(0))
    on_goto = tr.leg == 2
    assert on_goto.any()
    k = np.flatnonzero(on_goto)[-1]
    assert math.hypot(tr.x[k] - 1500.0, tr.y[k] - 900.0) < 40.0 + 30.0  # reached (one step's travel slack)
    assert isinstance(tr.legs[2], Goto) and isinstance(tr.legs[-1], P.Land)
    assert not tr.airborne[-1]  # and then it landed


def test_the_per_step_record_names_the_trajectory_columns() -> None:
    cols = [f.name for f in dataclasses.fields(Trajectory) if f.name not in ("legs", "first_loiter_t")]
    assert list(StepRecord._fields) == list(STEP_DTYPE.names or ()) and sorted(cols) == sorted(StepRecord._fields)
    steps = [StepRecord(0.1 * i, float(i), 2.0, 3.0, 0.0, 0.0, 0.0, 20.0, 0.5, 0.0, 0.1, 0.0, 10, 1, True)
             for i in range(3)]
    tr = Trajectory.from_steps(steps, [], (math.nan, math.nan))
    assert tr.x.tolist() == [0.0, 1.0, 2.0] and tr.mode.dtype == np.int64 and tr.airborne.dtype == bool
    assert tr.x.flags.c_contiguous


def test_mavlink_uses_the_dialects_enums() -> None:
    m = mavlink_dialect.load()
    ids = identity(m)
    assert (ids.autopilot_type, ids.autopilot_kind) == (m.MAV_TYPE_FIXED_WING, m.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert (ids.onboard_type, ids.onboard_kind) == (m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_AUTOPILOT_INVALID)
    assert ids.onboard_comp == m.MAV_COMP_ID_ONBOARD_COMPUTER and ids.autopilot_comp == m.MAV_COMP_ID_AUTOPILOT1
    assert ids.base_mode_armed & m.MAV_MODE_FLAG_SAFETY_ARMED
    assert int.from_bytes(ids.rssi_scan_id, "little") == m.MAVLINK_MSG_ID_RSSI_SCAN


def _old_truth_message(truth: dict[str, Any], vehicle: str) -> SimTruth:
    """simulator/__main__.py's dict-to-message conversion before the truth was typed (commit 5663662)."""
    def tx(t: dict[str, Any], role: str) -> TransmitterTruth:
        return TransmitterTruth(int(t["channel"]), role, float(t["lat"]), float(t["lon"]), float(t["height_m"]),
                                float(t["p0_dbm"]), float(t["d0_m"]), float(t["n"]), float(t["sigma_db"]))

    loiter = truth.get("loiter") or {}
    return SimTruth(
        t_ns=int(truth["t0_ns"]), vehicle=vehicle, scenario=str(truth["scenario"]), seed=int(truth["seed"]),
        transmitters=tuple([tx(t, "target") for t in truth["transmitters"]] + [tx(truth["beacon"], "beacon")]),
        loiter_lat=loiter.get("lat"), loiter_lon=loiter.get("lon"), loiter_radius_m=loiter.get("radius_m"),
        loiter_t_start_ns=loiter.get("t_start_ns"), loiter_t_end_ns=loiter.get("t_end_ns"),
    )


@pytest.mark.parametrize(("scenario", "seed"), [("demo", 1), ("gtu-flight", 2)])
def test_the_truth_is_typed_to_the_file_and_the_bus(scenario: str, seed: int) -> None:
    sim = simulate(scenario, seed, 300.0)
    assert isinstance(sim.sim_truth, SimulationTruth)
    doc = sim.sim_truth.as_dict()
    assert doc == sim.truth == json.loads(json.dumps(doc, indent=1))  # the file's document, JSON all through
    msg = sim.sim_truth.message("v1")
    assert msgspec.json.encode(msg) == msgspec.json.encode(_old_truth_message(doc, "v1"))  # the bus: unchanged
    assert [t.role for t in msg.transmitters] == ["target"] * len(doc["transmitters"]) + ["beacon"]

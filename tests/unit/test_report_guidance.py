"""The report's reading of guidance and calibrations: duplicates by value are one row,
each command is paired with the autopilot's answer to it."""

from __future__ import annotations

import pytest

from rssiloc.schemas.messages import Calibration, GuidanceAck, GuidanceCommand, GuidancePlan, Waypoint
from rssiloc.services.offline.report.analysis import calibration_rows
from rssiloc.services.offline.report.guidance import guidance_by_vehicle

pytestmark = pytest.mark.timeout(30)


def _cmd(seq: int, t_s: int, vehicle: str = "v1") -> GuidanceCommand:
    return GuidanceCommand(t_ns=t_s * 10**9, vehicle=vehicle, seq=seq, lat=40.8 + seq * 1e-3, lon=29.36, rel_alt_m=40.0)


def _ack(seq: int, t_s: float, result: str, vehicle: str = "v1") -> GuidanceAck:
    return GuidanceAck(t_ns=int(t_s * 10**9), vehicle=vehicle, seq=seq, result=result, command="mission-item")


def test_commands_are_paired_with_their_ack_and_duplicates_are_one() -> None:
    plans = [GuidancePlan(t_ns=5 * 10**9, vehicle="v1", state="engaged", waypoints=(Waypoint(40.81, 29.37, 40.0),)),
             GuidancePlan(t_ns=9 * 10**9, vehicle="v1", state="engaged",
                          waypoints=(Waypoint(40.82, 29.37, 40.0), Waypoint(40.83, 29.38, 40.0))),
             GuidancePlan(t_ns=12 * 10**9, vehicle="v1", state="found", waypoints=())]
    commands = [_cmd(1, 10), _cmd(1, 10), _cmd(2, 20), _cmd(3, 30), _cmd(1, 5, vehicle="v2")]
    acks = [_ack(1, 10.2, "accepted"), _ack(1, 10.2, "accepted"), _ack(2, 21, "rejected"), _ack(1, 6, "timeout", "v2"),
            _ack(9, 40, "accepted")]  # an ack of a command never recorded pairs with nothing
    g = guidance_by_vehicle(plans, commands, acks)
    assert sorted(g) == ["v1", "v2"]
    v1 = g["v1"]
    assert [(c.command.seq, c.result) for c in v1.commands] == [(1, "accepted"), (2, "rejected"), (3, "no-ack")]
    assert v1.counts() == {"accepted": 1, "rejected": 1, "timeout": 0, "not-sent": 0, "no-ack": 1}
    latest = v1.latest_plan  # the last plan with waypoints (the 'found' plan has none)
    assert latest is not None and len(latest.waypoints) == 2
    assert [(c.command.seq, c.result) for c in g["v2"].commands] == [(1, "timeout")]
    # an ack answers the newest command with its seq sent before it: a planner restarted at seq 1
    again = guidance_by_vehicle([], [_cmd(1, 10), _cmd(1, 50)], [_ack(1, 11, "rejected"), _ack(1, 51, "accepted")])
    assert [c.result for c in again["v1"].commands] == ["rejected", "accepted"]


def test_calibration_rows_are_distinct_by_value_with_where_they_were_found() -> None:
    cal = Calibration(t_ns=1, vehicle="v1", channel=0, p0_dbm=-43.8, d0_m=100.0, n=3.07, sigma_db=2.6,
                      n_samples=101, source="first-loiter")
    other = Calibration(t_ns=1, vehicle="v2", channel=0, p0_dbm=-43.8, d0_m=100.0, n=3.07, sigma_db=2.6,
                        n_samples=101, source="first-loiter")
    # the demo's recording holds the same calibration twice (two estimators on one bus) and the report recomputes it
    rows = calibration_rows([cal, cal, other], [cal])
    assert [(r.calibration, r.origin) for r in rows] == [(cal, "recorded, recomputed here"), (other, "recorded")]
    assert calibration_rows([], [cal, cal])[0].origin == "computed here" and len(calibration_rows([], [cal, cal])) == 1

"""The closed loop against a real ArduPilot (issue 25 items 2-4): ArduCopter SITL flies; `rssiloc simulate --follow`
is the radio world around it (afar, seed 0); `rssiloc ingest --accept-commands`, the estimator and `rssiloc planner
--engage` as in the field (tests/support/sitl_flight.py). Checked: every go-to ArduPilot received was acknowledged as
accepted, ArduPilot reported no fence breach, every command lay inside the fence, the estimator estimated, and
after the pilot's switch to LOITER no command follows later than 1 s of source time. Skips without the SITL binary."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from rssiloc.services.runtime.geo.fence import parse_fence
from rssiloc.services.runtime.geo.frame import geodesic_distance_m
from rssiloc.services.simulator.scenarios import fence_geojson
from tests.harness import LocalBus
from tests.support.sitl import binary
from tests.support.sitl_flight import NS, fly_sitl

pytestmark = [pytest.mark.integration, pytest.mark.timeout(420)]
MODE_STOP_S = 1.0


def test_planner_flies_arducopter_sitl(bus: LocalBus, tmp_path: Path) -> None:
    binary()  # skip here, before any service starts, on a machine without SITL
    f = fly_sitl(bus, tmp_path, "info", seed=0, budget_s=300.0, wall_limit_s=240.0)
    fence = parse_fence(json.loads(json.dumps(fence_geojson("afar"))))
    assert f.truth is not None, "the radio world published no truth"
    target = next(t for t in f.truth.transmitters if t.role == "target")
    assert len(f.commands) >= 3, (len(f.commands), f.logs["planner"][-3000:])
    refused = [(a.result, a.detail) for a in f.acks if a.result != "accepted"]
    assert refused == [], refused  # ArduPilot accepted every go-to it was sent (a refusal carries its reason)
    assert all(fence.contains_point(c.lat, c.lon, 0.0) for c in f.commands)
    assert f.fence_status is None or int(f.fence_status.breach_status) == 0, f.fence_status
    assert f.loiter_ns is not None, "the switch to LOITER never reached the bus"
    late = [c for c in f.commands if c.t_ns > f.loiter_ns + int(MODE_STOP_S * NS)]
    assert late == [], late
    ml = [e for e in f.estimates if e.channel == target.channel]
    assert ml, "no ml estimate"
    error_m = float(geodesic_distance_m(ml[-1].lat, ml[-1].lon, target.lat, target.lon))
    print(f"SITL closed loop: {len(f.commands)} commands, all accepted; ml error {error_m:.1f} m (95% radius "
          f"{ml[-1].radius95_m:.1f} m) after {(ml[-1].t_ns - f.airborne_ns) / NS:.0f} s airborne; {f.samples} "
          f"samples; {f.wall_s:.0f} s of wall")
    # how close it gets varies run to run against the real flight code (22, 44, 66 and 225 m in four runs here: the
    # planner's weakness issue 23 names); bench/bench_sitl.py measures it. Here the loop must close: estimates that
    # move and a finite region
    assert len({(round(e.lat, 5), round(e.lon, 5)) for e in ml}) >= 3 and math.isfinite(ml[-1].radius95_m or math.inf)

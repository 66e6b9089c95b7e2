"""`rssiloc report` draws the planner's geofence (issue 26: no fence on a closed-loop map): the one a recording
carries on /map/fence (`rssiloc recorder --fence`, as `rssiloc demo --closed-loop` records it), or `--fence FILE`;
a fence file that is not one is a clear error (exit 2). The reports run in this process (tests/support/cli_run.py:
four interpreters' start-up was a fifth of the test's time); test_report.py runs report through the console entry."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import msgspec
import pytest

from rssiloc.schemas import keys
from rssiloc.schemas.validation import encode
from rssiloc.services.offline.loaders import load
from rssiloc.services.offline.report.data import truth_from_json
from rssiloc.services.recorder.mcap_sink import McapSink
from rssiloc.services.runtime.foxglove.map import MapTopics
from rssiloc.services.runtime.geo.frame import offset_deg
from rssiloc.services.simulator.api import simulate
from tests.support.cli_run import run_in_process

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]
VEHICLE = "v1"


def square(lat: float, lon: float, half_m: float) -> list[list[float]]:
    """A closed lon/lat ring, a square of side 2 half_m about (lat, lon)."""
    east, north = [-half_m, half_m, half_m, -half_m, -half_m], [-half_m, -half_m, half_m, half_m, -half_m]
    la, lo = offset_deg(lat, lon, east, north)
    return [[float(b), float(a)] for a, b in zip(la, lo, strict=True)]


def fence_collection(home: dict[str, Any]) -> dict[str, Any]:
    """The flight box as the fence, with a no-go zone (a hole) near its middle."""
    outer, hole = square(home["lat"], home["lon"], 1500.0), square(home["lat"], home["lon"], 80.0)
    return {"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {},
            "geometry": {"type": "Polygon", "coordinates": [outer, hole[::-1]]}}]}


def report(path: Path, out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return run_in_process("report", str(path), "--out", str(out), "--method", "ml", "--log-level", "WARNING", *extra)


def test_the_recorded_fence_and_a_fence_file_are_drawn(tmp_path: Path) -> None:
    result = simulate("demo", seed=3)
    csv_path = tmp_path / "flight.csv"
    result.write_csv(csv_path)
    samples = [msgspec.structs.replace(s, vehicle=VEHICLE) for s in load(csv_path).samples]
    fence = fence_collection(result.truth["home"])
    mcap = tmp_path / "flight.mcap"
    with McapSink(mcap) as sink:
        truth = truth_from_json(result.truth, VEHICLE)
        sink.write(keys.truth(VEHICLE), "application/json;SimTruth", encode(truth), truth.t_ns)
        msg = MapTopics(json.dumps(fence)).fence_message(samples[0].t_ns)
        assert msg is not None
        sink.write_map(msg, samples[0].t_ns)
        for s in samples:
            sink.write(keys.rssi(VEHICLE, s.channel), "application/json;RssiSample", encode(s), s.t_ns)

    run = report(mcap, tmp_path / "recorded.html")
    assert run.returncode == 0, run.stderr
    page = (tmp_path / "recorded.html").read_text()
    assert 'id="map-v1-ch' in page and "-fence-0" in page and "-fence-1" in page  # the ring and its no-go zone

    run = report(csv_path, tmp_path / "plain.html")
    assert run.returncode == 0, run.stderr
    assert "-fence-0" not in (tmp_path / "plain.html").read_text()  # a CSV carries none

    fence_file = tmp_path / "box.geojson"
    fence_file.write_text(json.dumps(fence))
    run = report(csv_path, tmp_path / "given.html", "--fence", str(fence_file))
    assert run.returncode == 0, run.stderr
    assert "-fence-0" in (tmp_path / "given.html").read_text()

    fence_file.write_text("{not json")
    run = report(csv_path, tmp_path / "bad.html", "--fence", str(fence_file))
    assert run.returncode == 2 and "--fence" in run.stderr and "Traceback" not in run.stderr

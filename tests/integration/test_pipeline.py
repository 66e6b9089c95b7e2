"""The whole pipeline as separate processes over a real router: simulator -> ingest -> estimators -> recorder.

This is `rssiloc demo` (services/demo.py) run by the test; the MCAP it leaves is then read back independently with
the mcap library and checked against the simulator's own CSV and truth.
"""

from __future__ import annotations

import argparse
import csv
import json
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader

from rssiloc.schemas import keys
from rssiloc.schemas.messages import BY_NAME, Estimate, RssiSample, SimTruth
from rssiloc.schemas.validation import decode
from rssiloc.services.demo import EVERY, SITES, DemoResult, run_pipeline
from rssiloc.services.estimator import __main__ as estimator_cli
from rssiloc.services.estimator.engine import Estimator
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.foxglove.topics import is_map_topic
from tests.harness import local_bus

# one worker for this module under make test's --dist loadgroup: otherwise each worker that ran one of its tests
# built the module-scoped flight (the demo pipeline as processes, ~20 s of CPU) again
pytestmark = [pytest.mark.integration, pytest.mark.timeout(240), pytest.mark.xdist_group("pipeline")]
REPLAYED_METHODS = ("ml", "svd")


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> tuple[DemoResult, Path]:
    """One demo flight through the real pipeline, shared by the tests of this module."""
    out = tmp_path_factory.mktemp("pipeline")
    args = argparse.Namespace(scenario="demo", seed=2, speed=40.0, out_dir=out, timeout=180.0)
    return run_pipeline(args), out


def test_pipeline_end_to_end(flown: tuple[DemoResult, Path]) -> None:
    result, tmp_path = flown
    assert result.complete, result.rows

    with open(tmp_path / "flight.csv", newline="") as f:
        csv_rows = list(csv.DictReader(f))
    expected = Counter(int(r["channel"]) for r in csv_rows)

    schemas_seen: dict[str, str] = {}
    samples: list[RssiSample] = []
    estimates: list[Estimate] = []
    truths: list[SimTruth] = []
    with open(result.mcap_path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if is_map_topic(channel.topic):
                continue  # the Foxglove map topics derived from these (tests/integration/test_view_*.py)
            assert schema is not None and schema.encoding == "jsonschema" and channel.message_encoding == "json"
            schemas_seen[channel.topic] = schema.name
            msg = decode(BY_NAME[schema.name], message.data)  # every recorded payload is a valid message
            if isinstance(msg, RssiSample):
                samples.append(msg)
                assert message.publish_time == msg.t_ns
            elif isinstance(msg, Estimate):
                estimates.append(msg)
            elif isinstance(msg, SimTruth):
                truths.append(msg)

    # every reading the simulated sensor produced reached the recording through MAVLink, ingest and Zenoh, once
    assert Counter(s.channel for s in samples) == expected
    by_time = {(round(float(r["time_s"]) * 1e6), int(r["channel"])): float(r["rssi_dbm"]) for r in csv_rows}
    for s in samples:
        assert by_time[(s.t_ns // 1000, s.channel)] == pytest.approx(s.rssi_dbm, abs=1e-9)
    assert {"RssiSample", "VehiclePosition", "Estimate", "Calibration", "SimTruth"} <= set(schemas_seen.values())

    truth = json.loads((tmp_path / "truth.json").read_text())
    assert len(truths) == 1 and {t.channel for t in truths[0].transmitters} == \
        {t["channel"] for t in truth["transmitters"]} | {truth["beacon"]["channel"]}
    # both sites estimated every target channel, from source-timed samples; estimates are in the survey area
    assert {(e.site, e.method) for e in estimates} == {(site, m) for site, methods in SITES for m in methods}
    assert all(e.t_ns in {s.t_ns for s in samples} for e in estimates)
    for row in result.rows:
        assert row["error_m"] < 2000.0, row  # in the survey area; accuracy itself is measured in bench/

    # replay = live: the recorded samples, fed in recorded order to a fresh in-process estimator configured with the
    # demo's own flags, give the estimates the live processes published, to the last digit
    beacon = truth["beacon"]
    for site, methods in SITES:
        parser = estimator_cli.build_parser()
        flags = parser.parse_args(["--site", site, "--method", ",".join(methods), "--every", str(EVERY), "--beacon",
                                   f"{beacon['channel']},{beacon['lat']},{beacon['lon']},{beacon['height_m']}"])
        engine = Estimator(estimator_cli.make_config(parser, flags))
        offline: dict[tuple[int, str], Estimate] = {}
        for s in samples:
            for est in engine.on_sample(s).estimates:
                offline[(est.channel, est.method)] = est
        live = {(r["channel"], r["method"]): r for r in result.rows if r["site"] == site}
        assert set(offline) == set(live)
        for k, est in offline.items():
            assert (est.lat, est.lon, est.n_samples) == (live[k]["lat"], live[k]["lon"], live[k]["n_samples"])


def test_replay_into_a_fresh_estimator_gives_the_live_estimates(flown: tuple[DemoResult, Path], tmp_path: Path) -> None:
    """`rssiloc replay` of the recording's samples into a fresh estimator process: the estimates of the live run."""
    result, _out = flown
    beacon = result.truth["beacon"]
    live: dict[tuple[int, str], Estimate] = {}
    with open(result.mcap_path, "rb") as f:
        for schema, _channel, message in make_reader(f).iter_messages(log_time_order=True):
            if schema is not None and schema.name == "Estimate":
                est = decode(Estimate, message.data)
                if est.site == "gcs" and est.method in REPLAYED_METHODS:
                    live[(est.channel, est.method)] = est  # the last one of each
    with local_bus(tmp_path) as bus:
        got: dict[tuple[int, str], Estimate] = {}
        cond = threading.Condition()

        def on_estimate(_key: str, est: Estimate) -> None:
            with cond:
                got[(est.channel, est.method)] = est
                cond.notify_all()

        Bus(bus.session).subscribe(keys.estimate_all(site="replayed"), Estimate, on_estimate)
        est_proc = bus.start("estimator", "rssiloc.services.estimator", "--site", "replayed",
                             "--method", ",".join(REPLAYED_METHODS), "--every", str(EVERY), "--beacon",
                             f"{beacon['channel']},{beacon['lat']},{beacon['lon']},{beacon['height_m']}")
        bus.wait_alive("estimator", proc=est_proc)
        replay = bus.start("replay", "rssiloc.services.recorder.replay", str(result.mcap_path), "--max",
                           "--keys", "rssiloc/*/rssi/*")
        assert replay.wait(60) == 0, replay.log()
        deadline = time.monotonic() + 60
        with cond:
            while not all(k in got and got[k].n_samples == v.n_samples for k, v in live.items()):
                assert time.monotonic() < deadline, (got, live)
                cond.wait(0.5)
    for k, est in live.items():
        assert abs(got[k].lat - est.lat) < 1e-6 and abs(got[k].lon - est.lon) < 1e-6
        assert got[k].t_ns == est.t_ns  # source time: the replayed estimate is stamped like the live one

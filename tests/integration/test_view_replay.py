"""A recording with map topics replays cleanly, and `rssiloc view` fed by the replay derives them again: the replay
publishes only rssiloc keys (the /map/... topics are not Zenoh keys), the view's LocationFix of each replayed
estimate equals the recorded one, and `--no-map-topics` records the messages alone."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Estimate, SimTruth, TransmitterTruth, VehiclePosition
from rssiloc.services.runtime.foxglove import topics
from tests.harness import LocalBus, free_port, local_bus, start_recorder
from tests.support.foxglove_ws import FoxgloveClient, Received

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]
T0 = 1_714_554_000_000_000_000
ESTIMATES = [Estimate(T0 + i * 10**9, "v1", 0, "gcs", "ml", 40.8 + i * 1e-5, 29.36, 50 * (i + 1),
                      cov_ee_m2=400.0 + i, cov_en_m2=20.0, cov_nn_m2=300.0, radius95_m=60.0) for i in range(5)]
TRUTH = SimTruth(T0, "v1", "demo", 1, (TransmitterTruth(0, "target", 40.8, 29.36, 2.0, -55.0, 100.0, 2.5, 4.0),),
                 40.79, 29.35, 250.0, T0, T0 + 1)


def record(bus: LocalBus, out: Path, *flags: str) -> list[tuple[str, str | None]]:
    """(topic, schema) of every message a recorder wrote for the test's flight."""
    recorder, me, status = start_recorder(bus, out, *flags)
    me.publish(keys.truth("v1"), TRUTH)
    for i, est in enumerate(ESTIMATES):
        me.publish(keys.position("v1"), VehiclePosition(est.t_ns, "v1", 40.7 + i * 1e-3, 29.3, 150.0, 100.0))
        me.publish(keys.estimate("v1", 0, "gcs"), est)
    n = 1 + 2 * len(ESTIMATES)
    assert status.wait(lambda: any(m.counters.get("recorded", 0) >= n for _k, m in status.items), 30)
    assert recorder.stop() == 0, recorder.log()[-2000:]
    with open(out, "rb") as f:
        return [(c.topic, s.name if s else None) for s, c, _m in make_reader(f).iter_messages(log_time_order=True)]


def test_replay_leaves_map_topics_to_the_view(tmp_path: Path) -> None:
    with local_bus(tmp_path) as bus:
        rows = record(bus, tmp_path / "flight.mcap")
        map_rows = [(t, s) for t, s in rows if topics.is_map_topic(t)]
        assert (topics.estimate("v1", 0, "gcs", "ml"), "foxglove.LocationFix") in map_rows
        assert (topics.region95("v1", 0, "gcs", "ml"), "foxglove.GeoJSON") in map_rows
        assert (topics.loiter("v1"), "foxglove.GeoJSON") in map_rows
        assert (topics.stats("v1", 0, "gcs", "ml"), "rssiloc.RegionStats") in map_rows

        port = free_port()
        view = bus.start("view", "rssiloc", "view", "--port", str(port))
        bus.wait_alive("view", proc=view)
        with FoxgloveClient(f"ws://127.0.0.1:{port}") as client:
            client.poll(0.5)  # serverInfo taken; the view has no topic yet
            replay = bus.start("replay", "rssiloc", "replay", str(tmp_path / "flight.mcap"), "--max")
            want = [(e.lat, e.lon) for e in ESTIMATES]

            def fixes(got: list[Received]) -> list[tuple[float, float]]:
                return [(r.decoded.latitude, r.decoded.longitude) for r in got
                        if r.topic == topics.estimate("v1", 0, "gcs", "ml")]

            # the recorded estimates, in order (after the latest one the view found in the test's publisher cache)
            got = client.collect(lambda g: fixes(g)[-len(want):] == want, timeout=30)
        assert view.stop() == 0, view.log()[-2000:]  # a clean stop (SIGTERM)
        assert replay.wait(30) == 0, replay.log()[-2000:]
        assert "Traceback" not in replay.log() and "Traceback" not in view.log()
        assert fixes(got)[-len(want):] == want
        assert not any(t.startswith("rssiloc/") and "/map/" in t for t in (r.topic for r in got))


def test_no_map_topics_records_the_messages_alone(tmp_path: Path) -> None:
    with local_bus(tmp_path) as bus:
        rows = record(bus, tmp_path / "plain.mcap", "--no-map-topics")
    assert rows and not any(topics.is_map_topic(t) for t, _s in rows)

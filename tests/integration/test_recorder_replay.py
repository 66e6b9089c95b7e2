"""Recorder and replay as real processes over a real router: every message into MCAP, and back out unchanged."""

from __future__ import annotations

from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample
from rssiloc.schemas.validation import decode, encode
from tests.harness import LocalBus, Waiter, spawn, start_recorder

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]
N = 300


def samples() -> list[RssiSample]:
    t0 = 1_714_554_000_000_000_000
    return [RssiSample(t0 + i * 1_000_000_000, "v1", i % 3, 40.8 + i * 1e-5, 29.36, 150.0, 100.0, -60.0 - i % 40)
            for i in range(N)]


def test_record_then_replay_reproduces_the_stream(bus: LocalBus, tmp_path: Path) -> None:
    out = tmp_path / "rec.mcap"
    recorder, me, status = start_recorder(bus, out)
    sent = samples()
    for s in sent:
        me.publish(keys.rssi(s.vehicle, s.channel), s)
    bus.session.put("rssiloc/v1/junk", b"\x00not json", encoding=zenoh.Encoding.TEXT_PLAIN)
    assert status.wait(lambda: any(m.counters.get("recorded", 0) >= N + 1 for _k, m in status.items), 30)
    assert recorder.stop() == 0

    with open(out, "rb") as f:
        rows = list(make_reader(f).iter_messages(log_time_order=True))
    rssi_rows = [(c.topic, m) for s, c, m in rows if "/rssi/" in c.topic]
    assert [decode(RssiSample, m.data) for _t, m in rssi_rows] == sent
    assert all(m.publish_time == decode(RssiSample, m.data).t_ns for _t, m in rssi_rows)
    assert [t for t, _m in rssi_rows] == [keys.rssi("v1", s.channel) for s in sent]
    junk = [m.data for s, c, m in rows if c.topic == "rssiloc/v1/junk"]
    assert junk == [b"\x00not json"]

    got = Waiter()
    me.subscribe(keys.rssi_all(), RssiSample, got, history=False)  # the replay's samples, not me's own cache
    replay = spawn("replay", ["rssiloc.services.recorder.replay", str(out), "--max", "--keys", "rssiloc/*/rssi/*",
                              *bus.client_flags()], tmp_path)
    assert replay.wait(60) == 0, replay.log()
    assert got.wait(lambda: len(got.items) >= N, 30), len(got.items)
    assert [m for _k, m in got.items] == sent
    assert [encode(m) for _k, m in got.items] == [encode(s) for s in sent]

    # a key nobody subscribes to costs the wait budget once, then goes out regardless, and replay ends
    lonely = spawn("replay-lonely", ["rssiloc.services.recorder.replay", str(out), "--max", "--wait-s", "0.5",
                                     "--keys", "rssiloc/v1/junk", *bus.client_flags()], tmp_path)
    assert lonely.wait(60) == 0, lonely.log()
    assert "no subscriber matched rssiloc/v1/junk" in lonely.log()
    assert "replayed 1 messages" in lonely.log()


@pytest.mark.parametrize("bad", ["-1", "nan", "inf"])
def test_replay_refuses_a_bad_wait(bad: str, tmp_path: Path) -> None:
    proc = spawn("replay-bad", ["rssiloc.services.recorder.replay", str(tmp_path / "x.mcap"), "--wait-s", bad],
                 tmp_path)
    assert proc.wait(30) == 2
    assert "--wait-s" in proc.log()

"""A real recorder process against hostile bytes on the bus: it records what follows, the file reads
to its end; an existing --out is never touched; a damaged recording replays what is intact and says `recover`."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample
from rssiloc.schemas.validation import encode
from rssiloc.services.recorder.mcap_sink import McapSink
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from tests.harness import LocalBus, Proc, Waiter, start_recorder

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]
T0 = 1_714_554_000_000_000_000
VALID = 30


def rows_of(path: Path) -> list[tuple[str, bytes, int, int]]:
    """Every message in file order, through the mcap library's reader with CRCs checked: the file reads to the end."""
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        rows = reader.iter_messages(log_time_order=False)  # file order: the order received
        return [(c.topic, m.data, m.publish_time, m.log_time) for _s, c, m in rows]


def send_hostile_then_valid(me: Bus, hostile: bytes, key: str, encoding: str) -> list[int]:
    me.session.put(key, hostile, encoding=zenoh.Encoding(encoding))
    sent = []
    for i in range(VALID):
        msg = RssiSample(T0 + i, "v1", 0, 40.8, 29.36, 150.0, 100.0, -70.0)
        me.publish(keys.rssi("v1", 0), msg)
        sent.append(msg.t_ns)
    return sent


def stop_when_recorded(recorder: Proc, status: Waiter, n: int) -> None:
    assert status.wait(lambda: any(m.counters.get("recorded", 0) >= n for _k, m in status.items), 30), \
        recorder.log()[-3000:]
    recorder.signal(signal.SIGTERM)
    assert recorder.wait(20) == 0, recorder.log()[-3000:]


@pytest.mark.parametrize("t_ns", [2**64, 18_446_744_073_709_551_615_000])  # 2^64; UINT64_MAX us as ingest made it
def test_t_ns_beyond_u64_is_recorded_and_recording_goes_on(bus: LocalBus, tmp_path: Path, t_ns: int) -> None:
    out = tmp_path / "wild.mcap"
    recorder, me, status = start_recorder(bus, out)
    hostile = json.dumps({"t_ns": t_ns, "vehicle": "v1", "channel": 0}).encode()
    sent = send_hostile_then_valid(me, hostile, keys.rssi("v1", 0), "application/json;RssiSample")
    stop_when_recorded(recorder, status, VALID + 1)
    rows = rows_of(out)
    data = [d for k, d, _p, _l in rows if k == keys.rssi("v1", 0)]
    assert data[0] == hostile and [json.loads(d)["t_ns"] for d in data[1:]] == sent
    wild = next(r for r in rows if r[1] == hostile)
    assert wild[2] == wild[3]  # its publish_time fell back to the log time


def test_deep_json_on_any_key_is_survived(bus: LocalBus, tmp_path: Path) -> None:
    out = tmp_path / "deep.mcap"
    recorder, me, status = start_recorder(bus, out)
    hostile = b"[" * 5_000 + b"]" * 5_000  # 10 kB of nested arrays: RecursionError before
    sent = send_hostile_then_valid(me, hostile, "rssiloc/v1/anything", "application/json")
    stop_when_recorded(recorder, status, VALID + 1)
    rows = rows_of(out)
    assert [json.loads(d)["t_ns"] for k, d, _p, _l in rows if k == keys.rssi("v1", 0)] == sent
    assert [d for k, d, _p, _l in rows if k == "rssiloc/v1/anything"] == [hostile]


def test_existing_out_is_never_touched(bus: LocalBus, tmp_path: Path) -> None:
    out = tmp_path / "flight.mcap"
    out.write_bytes(b"yesterday's flight")
    recorder, me, status = start_recorder(bus, out)
    sent = send_hostile_then_valid(me, encode(RssiSample(T0 - 1, "v1", 0, 40.8, 29.36, 150.0, 100.0, -70.0)),
                                   keys.rssi("v1", 0), "application/json;RssiSample")
    stop_when_recorded(recorder, status, VALID + 1)
    assert out.read_bytes() == b"yesterday's flight"
    fresh = tmp_path / "flight-1.mcap"
    assert [json.loads(d)["t_ns"] for k, d, _p, _l in rows_of(fresh) if k == keys.rssi("v1", 0)] == [T0 - 1, *sent]
    assert f"{out} exists: not touched; recording to {fresh} instead" in recorder.log()


def test_replay_of_a_crashed_recording_sends_what_is_intact_then_names_recover(bus: LocalBus, tmp_path: Path) -> None:
    whole = tmp_path / "whole.mcap"
    with McapSink(whole, chunk_size=10**9) as sink:
        for i in range(60):
            msg = RssiSample(T0 + i, "v1", 0, 40.8, 29.36, 150.0, 100.0, -70.0)
            sink.write(keys.rssi("v1", 0), "application/json;RssiSample", encode(msg), 1_000 + i)
            if i % 20 == 19:
                sink.flush()
    with open(whole, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    third = sorted(c.chunk_start_offset for c in summary.chunk_indexes)[2]
    crashed = tmp_path / "crashed.mcap"
    crashed.write_bytes(whole.read_bytes()[:third + 40])  # killed while writing the third chunk: no footer
    got = Waiter()
    me = Bus(bus.session)
    me.subscribe(keys.rssi("v1", 0), RssiSample, got)
    replay = bus.start("replay", "rssiloc.services.recorder.replay", str(crashed), "--max")
    assert replay.wait(30) == 1
    assert got.wait(lambda: len(got.items) >= 40, 10)
    assert sorted(m.t_ns for _k, m in got.items) == [T0 + i for i in range(40)]
    log = replay.log()
    assert f"rssiloc recover {crashed}" in log and "Traceback" not in log


def test_poison_in_a_publishers_cache_does_not_stop_a_starting_recorder(bus: LocalBus, tmp_path: Path) -> None:
    me = Bus(bus.session)
    poison = json.dumps({"t_ns": 2**64 + 1, "vehicle": "v1", "channel": 0}).encode()
    me.publish_raw(keys.rssi("v1", 0), "RssiSample", poison, cache=10)  # as ingest cached it, before any recorder
    me.publish_raw(keys.rssi("v1", 0), "RssiSample", b"[" * 5_000 + b"]" * 5_000, cache=10)
    out = tmp_path / "late.mcap"
    for attempt in range(2):  # a restarted recorder meets the same cache again
        recorder, _me, status = start_recorder(bus, out)
        stop_when_recorded(recorder, status, 2)
        path = out if attempt == 0 else tmp_path / "late-1.mcap"
        data = [d for k, d, _p, _l in rows_of(path) if k == keys.rssi("v1", 0)]
        assert data[:2] == [poison, b"[" * 5_000 + b"]" * 5_000], attempt

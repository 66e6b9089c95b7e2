"""Poison already in a publisher's cache cannot crash-loop a restarted consumer.

The test's own session plays ingest: zenoh.ext AdvancedPublishers (cache) on rssiloc/v1/rssi/{0,1,2} and
rssiloc/v1/calibration/3 hold hostile payloads (lat 90, t_ns 2^63 and 2^64, nested JSON, NaN, a payload whose
vehicle is not its key's, schema-valid extremes, garbage bytes) among 200 valid samples of channel 0. An estimator and
a recorder start against that cache; the estimator is SIGKILLed and started again (it re-reads the whole cache).
Both stay alive; each estimator run publishes the final estimate of the valid samples; the recorder's file reads to
the end and holds every valid sample."""

from __future__ import annotations

import json
import signal
from collections.abc import Callable
from pathlib import Path

import pytest
from mcap.reader import make_reader

from rssiloc.schemas import keys
from rssiloc.schemas.messages import T_NS_MAX, Calibration, Estimate, RssiSample, ServiceStatus
from rssiloc.schemas.validation import decode, encode
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.geo.frame import geodesic_distance_m
from tests.harness import LocalBus, Waiter, start_recorder, wait_until
from tests.support.synthetic import flight

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]
N = 200
TX = (40.806, 29.359)


def sample_json(**over: object) -> bytes:
    base = json.loads(encode(RssiSample(1_714_554_000_000_000_000, "v1", 0, *TX, 150.0, 100.0, -70.0)))
    base.update(over)
    return json.dumps(base).encode()


def hostile(channel: int) -> list[bytes]:
    """Payloads for rssiloc/v1/rssi/{channel}: what killed or could kill a consumer."""
    nested = b"[" * 5000 + b"]" * 5000  # 10 kB of nested arrays: RecursionError in a naive reader
    return [
        sample_json(channel=channel, lat=90.0),  # schema-valid; every estimator died on it (frame centre)
        sample_json(channel=channel, lat=-90.0, lon=180.0),
        sample_json(channel=channel, t_ns=2**63),  # OverflowError in int64 arrays
        sample_json(channel=channel, t_ns=2**64 + 7),  # struct.error in the recorder
        sample_json(channel=channel, t_ns=T_NS_MAX, rssi_dbm=50.0, alt_m=20000.0, rel_alt_m=-1000.0),  # extremes
        sample_json(channel=channel, t_ns=0, rssi_dbm=-200.0),
        sample_json(channel=channel, vehicle="v2"),  # speaks for another vehicle: the key says v1
        sample_json(channel=(channel + 1) % 256),  # ... or for another channel
        sample_json(channel=channel, lat=float("nan")).replace(b"NaN", b"NaN"),  # json.dumps writes NaN
        sample_json(channel=channel, rssi_dbm=1e400),  # Infinity after parsing
        sample_json(channel=channel, lat={"x": [[[[1]]]]}),
        nested,
        b"\xff\xfe garbage",
        b"",
    ]


@pytest.mark.timeout(180)
def test_hostile_cache_neither_kills_nor_crash_loops_estimator_or_recorder(bus: LocalBus, tmp_path: Path) -> None:
    me = Bus(bus.session)
    f = flight(*TX, n=N)
    valid = f.samples(vehicle="v1", channel=0)
    poison = {0: hostile(0), 1: hostile(1), 2: hostile(2)}
    # ingest's cache: the poison first (on the valid samples' own key too), then the valid flight with more poison
    # in the middle of it
    for ch in (1, 2):
        for p in poison[ch]:
            me.publish_raw(keys.rssi("v1", ch), "RssiSample", p, cache=1000)
    key0 = keys.rssi("v1", 0)
    for p in poison[0][:7]:
        me.publish_raw(key0, "RssiSample", p, cache=1000)
    for i, s in enumerate(valid):
        me.publish_raw(key0, "RssiSample", encode(s), cache=1000)
        if i == N // 2:
            for p in poison[0][7:]:
                me.publish_raw(key0, "RssiSample", p, cache=1000)
    bad_cal = json.loads(encode(Calibration(1, "v1", 3, -40.0, 100.0, 2.0, 0.0, 0, "manual")))
    for over in ({"n": 0.0}, {"d0_m": -1.0}, {"vehicle": "v9"}, {"t_ns": 2**63}, {"p0_dbm": 50.0, "n": 10.0}):
        me.publish_raw(keys.calibration("v1", 3), "Calibration", json.dumps({**bad_cal, **over}).encode(), cache=10)

    out = tmp_path / "poisoned.mcap"
    recorder, _me2, _rec_status = start_recorder(bus, out)
    estimates = Waiter()
    me.subscribe(keys.estimate_all(), Estimate, estimates)
    status = Waiter()
    me.subscribe(keys.status("all", "estimator"), ServiceStatus, status)

    def finals() -> list[Estimate]:
        return [e for _k, e in estimates.items if e.n_samples == N and e.channel == 0]

    for run in (1, 2):
        est = bus.start(f"estimator-{run}", "rssiloc.services.estimator", "--site", "gcs", "--method", "ml")
        bus.wait_alive("estimator", proc=est)
        # every run re-reads the whole cache and gets to the valid samples' final estimate
        log_of: Callable[[], str] = est.log
        enough: Callable[[], bool] = (lambda r: lambda: len(finals()) >= r)(run)
        wait_until(enough, 60, log_of, watch=[est, recorder])
        # the poison was counted by reason, not raised (status every 5 s)
        assert status.wait(lambda: any(m.counters.get("rejected_key_mismatch", 0) >= 2
                                       and m.counters.get("rejected_bad_message", 0) >= 8
                                       for _k, m in status.items[len(status.items) - 1:]), 20), \
            (status.items[-1:], est.log()[-3000:])
        assert est.running() and recorder.running()
        if run == 1:
            with status.cond:
                status.items.clear()
            est.signal(signal.SIGKILL)
            est.wait(10)
    for e in finals():
        assert float(geodesic_distance_m(e.lat, e.lon, *TX)) < 30.0 and e.vehicle == "v1"
    assert "Traceback" not in est.log()

    assert recorder.stop() == 0, recorder.log()[-3000:]
    with open(out, "rb") as fh:
        got = []
        for _schema, channel, message in make_reader(fh).iter_messages():  # reads to the end: no exception
            if channel.topic == key0:
                try:
                    got.append(decode(RssiSample, message.data))
                except ValueError:
                    continue  # a hostile payload, recorded as it came: the file's business is what was said
    want = {s.t_ns for s in valid}
    assert want <= {s.t_ns for s in got if s.vehicle == "v1"}, f"{len(want - {s.t_ns for s in got})} missing"

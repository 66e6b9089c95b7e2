"""Recovery misses are counted (issue 13, item 5): a subscriber whose link drops while its publisher goes on recovers
what the publisher's cache still holds and counts the rest as `missed_samples` / `missed_samples_<row>`; every
service with history subscribers (estimator, recorder) reports the counters in its status from the start.

The outage is a real one: the subscriber's session reaches the router through a loopback TCP relay the test cuts
(every connection closed, new ones refused) and restores; zenoh's client reconnects by itself.
"""

from __future__ import annotations

import contextlib
import socket
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample, ServiceStatus
from rssiloc.services.runtime.bus.processes import client_config
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from tests.harness import LocalBus, Waiter, start_recorder, wait_until
from tests.support.synthetic import flight

CACHE = 2  # the publisher keeps the last 2 samples: a longer outage loses samples for good


class Relay:
    """A TCP relay 127.0.0.1:port -> target that can be cut (connections closed, new ones refused) and restored."""

    def __init__(self, target: tuple[str, int]) -> None:
        self.target = target
        self.cut = False
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = int(self.listener.getsockname()[1])
        self.conns: list[socket.socket] = []
        self.lock = threading.Lock()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.listener.accept()
            except OSError:  # closed
                return
            with self.lock:
                if self.cut:
                    conn.close()
                    continue
                try:
                    upstream = socket.create_connection(self.target)
                except OSError:  # the router is not there (yet): refuse this one as a cut would
                    conn.close()
                    continue
                self.conns += [conn, upstream]
            for a, b in ((conn, upstream), (upstream, conn)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    @staticmethod
    def _pump(a: socket.socket, b: socket.socket) -> None:
        try:
            while data := a.recv(65536):
                b.sendall(data)
        except OSError:
            pass
        for s in (a, b):  # closed here too: a socket left to the garbage collector is a ResourceWarning (an error)
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            s.close()

    def drop(self) -> None:
        with self.lock:
            self.cut = True
            for s in self.conns:
                try:
                    s.shutdown(socket.SHUT_RDWR)
                    s.close()
                except OSError:
                    pass
            self.conns = []

    def restore(self) -> None:
        with self.lock:
            self.cut = False

    def close(self) -> None:
        self.drop()
        self.listener.close()


@pytest.fixture
def relay(bus: LocalBus) -> Iterator[Relay]:
    host, port = bus.endpoint.split("/", 1)[1].rsplit(":", 1)
    r = Relay((host, int(port)))
    try:
        yield r
    finally:
        r.close()


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_an_outage_longer_than_the_cache_is_counted_as_misses(bus: LocalBus, relay: Relay) -> None:
    pub = Bus(bus.session)
    conf = client_config(f"tcp/127.0.0.1:{relay.port}")
    conf.insert_json5("connect/timeout_ms", '{"client": -1}')  # reconnect after the cut, whatever it takes
    conf.insert_json5("connect/exit_on_failure", '{"client": false}')
    sub = Bus(zenoh.open(conf))
    try:
        got = Waiter()
        sub.subscribe(keys.rssi_all(), RssiSample, got)  # the registry's rssi row: history and recovery
        assert sub.counters.snapshot()["missed_samples_rssi"] == 0  # in the status before anything is missed
        samples = flight(40.806, 29.359, n=12).samples(vehicle="v1")
        key = keys.rssi("v1", 0)
        for i, s in enumerate(samples[:3]):
            pub.publish(key, s, cache=CACHE)
            assert got.wait(lambda n=i + 1: len(got.items) >= n, 10)  # type: ignore[misc]
        relay.drop()
        wait_until(lambda: not list(sub.session.info.routers_zid()), 10, "the cut was not noticed")
        for s in samples[3:11]:  # 8 samples published while the subscriber is away; the cache keeps the last 2
            pub.publish(key, s, cache=CACHE)
        relay.restore()
        wait_until(lambda: bool(list(sub.session.info.routers_zid())), 20, "no reconnection")
        pub.publish(key, samples[11], cache=CACHE)

        def accounted() -> bool:  # every sample is either received or counted missing
            return len({m.t_ns for _k, m in got.items}) + sub.counters["missed_samples"] == len(samples)

        wait_until(accounted, 20, lambda: f"received {len(got.items)}, counters {sub.counters.snapshot()}")
        received = [m.t_ns for _k, m in got.items]
        assert received == sorted(set(received))  # in order, no duplicate
        assert received[:3] == [s.t_ns for s in samples[:3]] and received[-1] == samples[11].t_ns
        missed = sub.counters["missed_samples"]
        assert 1 <= missed <= 8 - CACHE + 1, (missed, received)  # at least the outage minus what the cache held
        assert sub.counters["missed_samples_rssi"] == missed
    finally:
        sub.close()


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_estimator_and_recorder_report_misses_in_their_status(bus: LocalBus, tmp_path: Path) -> None:
    est = bus.start("estimator", "rssiloc.services.estimator", "--site", "gcs")
    bus.wait_alive("estimator", proc=est)
    statuses = Waiter()
    me = Bus(bus.session)
    me.subscribe(keys.status("all", "estimator"), ServiceStatus, statuses)  # every 5 s
    recorder, _me, rec_status = start_recorder(bus, tmp_path / "r.mcap")
    assert rec_status.wait(lambda: bool(rec_status.items), 20), recorder.log()
    assert statuses.wait(lambda: bool(statuses.items), 20), est.log()
    rec = rec_status.items[-1][1].counters
    assert rec["missed_samples"] == 0 and {"missed_samples_rssi", "missed_samples_calibration",
                                           "missed_samples_truth"} <= set(rec), rec
    counters = statuses.items[-1][1].counters
    assert counters["missed_samples"] == 0 and counters["missed_samples_rssi"] == 0, counters
    assert counters["missed_samples_calibration"] == 0
    assert est.stop() == 0 and recorder.stop() == 0

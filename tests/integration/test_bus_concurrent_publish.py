"""Two threads publishing on one key lose nothing (the GCS relay republishes live and catch-up samples at once).

zenoh-ext's AdvancedPublisher numbers a sample when its put is built and caches and sends it after: two unserialised
puts can send N+1 before N is cached, so the subscriber's recovery query for N finds nothing and N is dropped as a
miss when it arrives. `Bus` serialises the puts of each publisher; this test publishes from two threads through a
real router and counts every sample at a history+recovery subscriber on another session.
"""

from __future__ import annotations

import threading

import pytest
import zenoh

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample
from rssiloc.services.runtime.bus.processes import client_config
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from tests.harness import LocalBus, Waiter

PER_THREAD = 1500  # samples each thread publishes; the race showed within a few hundred on a loaded 2-core machine


def _sample(k: int) -> RssiSample:
    return RssiSample(t_ns=k + 1, vehicle="v1", channel=0, lat=40.806, lon=29.359, alt_m=120.0, rel_alt_m=40.0,
                      rssi_dbm=-60.0 - (k % 30))


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_two_threads_publishing_one_key_lose_nothing(bus: LocalBus) -> None:
    pub = Bus(bus.session)
    sub = Bus(zenoh.open(client_config(bus.endpoint)))
    try:
        got = Waiter()
        sub.subscribe(keys.rssi_all(), RssiSample, got)  # the registry's rssi row: history and recovery
        key = keys.rssi("v1", 0)
        pub.publish(key, _sample(2 * PER_THREAD))  # the subscriber has seen this publisher before the race starts
        assert got.wait(lambda: len(got.items) >= 1, 30)

        def publish_every_other(first: int) -> None:
            for i in range(PER_THREAD):
                pub.publish(key, _sample(first + 2 * i))

        threads = [threading.Thread(target=publish_every_other, args=(j,)) for j in (0, 1)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        total = 2 * PER_THREAD + 1

        def missed() -> int:
            return int(sub.counters.snapshot()["missed_samples_rssi"])

        assert got.wait(lambda: len(got.items) + missed() >= total, 60), f"{len(got.items)} of {total} arrived"
        assert missed() == 0, f"{missed()} missed"
        assert sorted(m.t_ns for _k, m in got.items) == list(range(1, total + 1))
    finally:
        sub.session.close()

"""Status counters are per vehicle where they claim to be. An estimator following one vehicle
publishes its status under that vehicle, counting that vehicle's inputs only, while another vehicle (and one
impersonating it in the payload) talks on the same bus."""

from __future__ import annotations

import pytest

from rssiloc.schemas import keys
from rssiloc.schemas.messages import ServiceStatus
from rssiloc.schemas.validation import encode
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from tests.harness import LocalBus, Waiter
from tests.support.synthetic import flight

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]


def test_a_vehicle_status_counts_only_that_vehicle(bus: LocalBus) -> None:
    est = bus.start("estimator", "rssiloc.services.estimator", "--site", "gcs", "--vehicle", "v1")
    bus.wait_alive("estimator", proc=est)
    me = Bus(bus.session)
    status = Waiter()
    me.subscribe(f"{keys.ROOT}/*/status/estimator", ServiceStatus, status)
    f = flight(40.806, 29.359, n=30)
    for s in f.samples(vehicle="v1"):
        me.publish(keys.rssi("v1", 0), s)
    for s in f.samples(vehicle="v2"):  # another vehicle: not followed, not counted
        me.publish(keys.rssi("v2", 0), s)
    for s in f.samples(vehicle="v2")[:5]:  # v2 speaking as v1 (its own id in the payload): rejected under v1
        me.publish_raw(keys.rssi("v1", 0), "RssiSample", encode(s))

    def done() -> bool:
        return any(m.counters.get("samples", 0) == 30 and m.counters.get("rejected_key_mismatch", 0) == 5
                   for _k, m in status.items)

    assert status.wait(done, 30), (status.items, est.log()[-2000:])
    with status.cond:
        assert {k for k, _m in status.items} == {keys.status("v1", "estimator")}
        assert all(m.vehicle == "v1" and m.counters.get("samples", 0) <= 30 for _k, m in status.items)

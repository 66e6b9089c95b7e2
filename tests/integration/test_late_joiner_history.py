"""Late joiners through the registry's delivery (issue 13, item 5), on real Zenoh: a subscriber that joins after the
publishing gets, with no flag of its own, what each row says: every cached sample of rssi (as deep as the publisher's
cache: ingest's --cache overrides the registry), the latest calibration, estimate and status, and no position (a
plain row; its latest is what a plain `get` returns)."""

from __future__ import annotations

from typing import Any

import pytest
import zenoh

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Calibration, Estimate, RssiSample, ServiceStatus, VehiclePosition
from rssiloc.services.runtime.bus.processes import client_config
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.bus.zenoh_flags import build_config
from tests.harness import LocalBus, Waiter
from tests.support.synthetic import flight

N = 30
SHALLOW = 5  # the second publisher's rssi depth, as `rssiloc ingest --cache 5` sets it


def estimate(t_ns: int, n: int) -> Estimate:
    return Estimate(t_ns, "v1", 0, "gcs", "svd", 40.806, 29.359, n)


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_a_late_subscriber_gets_what_the_registry_caches(bus: LocalBus) -> None:
    deep = Bus(bus.session)  # ingest with the registry's depth (3600)
    shallow_session = zenoh.open(client_config(bus.endpoint))
    shallow = Bus(shallow_session)
    shallow.set_cache("rssi", SHALLOW)
    try:
        f = flight(40.806, 29.359, n=N)
        for s in f.samples(vehicle="v1", channel=0):
            deep.publish(keys.rssi("v1", 0), s)
        for s in f.samples(vehicle="v2", channel=1):
            shallow.publish(keys.rssi("v2", 1), s)
        t0 = int(f.t_ns[0])
        for i in range(3):
            deep.publish(keys.position("v1"), VehiclePosition(t0 + i, "v1", 40.8, 29.3, 150.0, 100.0 + i))
            deep.publish(keys.calibration("v1", 0), Calibration(t0 + i, "v1", 0, -40.0 - i, 100.0, 2.0, 0.0, 0,
                                                                "manual"))
            deep.publish(keys.estimate("v1", 0, "gcs"), estimate(t0 + i, 10 + i))
            deep.publish(keys.status("v1", "ingest"), ServiceStatus(t0 + i, "v1", "ingest", "i1", {"n": i}, "0"))

        late_session = zenoh.open(client_config(bus.endpoint))
        late = Bus(late_session)
        try:
            got: dict[str, Waiter] = {name: Waiter() for name in ("rssi", "position", "calibration", "estimate",
                                                                   "status")}
            late.subscribe(keys.rssi_all(), RssiSample, got["rssi"])  # no history flag: the registry's row
            late.subscribe(f"{keys.ROOT}/*/position", VehiclePosition, got["position"])
            late.subscribe(keys.calibration_all(), Calibration, got["calibration"])
            late.subscribe(keys.estimate_all(), Estimate, got["estimate"])
            late.subscribe(f"{keys.ROOT}/*/status/*", ServiceStatus, got["status"])

            def count(name: str, key: str) -> int:
                return sum(1 for k, _m in got[name].items if k == key)

            assert got["rssi"].wait(lambda: count("rssi", keys.rssi("v1", 0)) == N
                                    and count("rssi", keys.rssi("v2", 1)) == SHALLOW, 20), len(got["rssi"].items)
            for name in ("calibration", "estimate", "status"):
                assert got[name].wait(lambda n=name: len(got[n].items) >= 1, 20), name  # type: ignore[misc]
            # the history is the publishers' cache: all N of the deep one, the newest SHALLOW of the other, in order
            v2 = [m.t_ns for k, m in got["rssi"].items if k == keys.rssi("v2", 1)]
            assert v2 == [int(t) for t in f.t_ns[-SHALLOW:]]
            # cache 1: only the latest calibration, estimate and status
            assert [m.p0_dbm for _k, m in got["calibration"].items] == [-42.0]
            assert [m.n_samples for _k, m in got["estimate"].items] == [12]
            assert [m.counters for _k, m in got["status"].items] == [{"n": 2}]
            # a live sample after the join arrives once more, through the same subscriber
            live = f.samples(vehicle="v1", channel=0)[-1]
            deep.publish(keys.position("v1"), VehiclePosition(t0 + 9, "v1", 40.8, 29.3, 150.0, 109.0))
            assert got["position"].wait(lambda: len(got["position"].items) == 1, 20)
            # position is plain: nothing of the three published before the join, only the live one
            assert [m.rel_alt_m for _k, m in got["position"].items] == [109.0]
            deep.publish(keys.rssi("v1", 0), live)
            assert got["rssi"].wait(lambda: count("rssi", keys.rssi("v1", 0)) == N + 1, 20)
            # and a plain get has every row's latest state, the position included
            replies: dict[str, Any] = {}
            for reply in late_session.get("rssiloc/v1/**", timeout=10.0):
                assert reply.ok is not None
                replies[str(reply.ok.key_expr)] = reply.ok.payload.to_bytes()
            assert set(replies) == {keys.position("v1"), keys.calibration("v1", 0), keys.estimate("v1", 0, "gcs"),
                                    keys.status("v1", "ingest")}
            assert late.counters["missed_samples"] == 0  # nothing was lost on loopback
        finally:
            late.close()
    finally:
        shallow.close()


@pytest.mark.timeout(30)
def test_ingests_cache_flag_sets_the_rssi_depth_of_its_bus() -> None:
    from rssiloc.services.ingest.__main__ import build_parser
    from rssiloc.services.ingest.publisher import Publisher

    bus = Bus(zenoh.open(build_config(listen=["tcp/127.0.0.1:0"])))  # a loopback peer, scouting off
    try:
        args = build_parser().parse_args(["--cache", "7"])
        Publisher(bus, args.cache, "i1", None)
        assert bus.cache_depth(keys.rssi("v1", 3)) == 7
        assert bus.cache_depth(keys.position("v1")) == 0  # plain: --cache is the samples' depth only
        assert bus.cache_depth(keys.status("v1", "ingest")) == 1
        assert build_parser().parse_args([]).cache == keys.BY_NAME["rssi"].cache == 3600
    finally:
        bus.close()

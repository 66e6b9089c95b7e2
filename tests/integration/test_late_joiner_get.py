"""A stranger with plain zenoh (no zenoh-ext) gets the current state with one `get("rssiloc/**")` (issue 13, item 5).

An estimator process estimates from samples the test publishes as ingest would, with a calibration an operator's bus
publishes; a fresh session, opened after all of it, asks `get("rssiloc/**")` and receives the latest calibration,
estimate and status, each with its `application/json;<Message>` encoding, each decoding as its registry message.
"""

from __future__ import annotations

from typing import Any

import pytest
import zenoh

from rssiloc.schemas import keys
from rssiloc.schemas.messages import BY_NAME, Calibration, Estimate, ServiceStatus
from rssiloc.schemas.validation import decode
from rssiloc.services.runtime.bus.processes import client_config
from rssiloc.services.runtime.bus.zenoh_bus import Bus, schema_name
from tests.harness import LocalBus, Waiter
from tests.support.synthetic import flight

N = 60
EVERY = 20


def stranger_get(endpoint: str, selector: str) -> dict[str, tuple[str, Any]]:
    """A fresh plain-zenoh session's `get`: key -> (schema name, decoded message), decoded by the registry's row."""
    got: dict[str, tuple[str, Any]] = {}
    with zenoh.open(client_config(endpoint)) as session:
        for reply in session.get(selector, timeout=10.0):
            assert reply.ok is not None, reply.err
            sample = reply.ok
            key, name = str(sample.key_expr), schema_name(sample.encoding)
            spec, _ids = keys.parse(key)
            assert name is not None and spec.message is BY_NAME[name], (key, str(sample.encoding))
            got[key] = (name, decode(spec.message, sample.payload.to_bytes()))
    return got


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_a_plain_get_returns_calibration_estimates_and_status(bus: LocalBus) -> None:
    est = bus.start("estimator", "rssiloc.services.estimator", "--site", "gcs", "--method", "svd",
                    "--every", str(EVERY), "--instance", "e1")
    bus.wait_alive("estimator", proc=est)
    me = Bus(bus.session)
    estimates, statuses = Waiter(), Waiter()
    me.subscribe(keys.estimate_all(), Estimate, estimates)
    me.subscribe(keys.status("all", "estimator"), ServiceStatus, statuses)
    f = flight(40.806, 29.359, n=N)
    # the operator's calibration first, then the samples, through the registry's delivery (nobody passes a cache)
    cal = Calibration(int(f.t_ns[0]), "7", 0, -40.0, 100.0, 2.0, 0.0, 0, "manual")
    me.publish(keys.calibration("7", 0), cal)
    for s in f.samples(vehicle="7"):
        me.publish(keys.rssi("7", 0), s)
    assert estimates.wait(lambda: any(e.n_samples == N for _k, e in estimates.items), 30), est.log()
    assert statuses.wait(lambda: any(m.counters.get("samples") == N for _k, m in statuses.items), 30), est.log()

    got = stranger_get(bus.endpoint, "rssiloc/**")
    assert got[keys.calibration("7", 0)] == ("Calibration", cal)
    name, estimate = got[keys.estimate("7", 0, "gcs")]
    assert name == "Estimate" and estimate.n_samples == N and estimate.method == "svd"  # the latest, not the first
    name, status = got[keys.status("all", "estimator")]
    assert name == "ServiceStatus" and status.instance == "e1" and status.counters["samples"] == N
    # samples are a stream, recovered through AdvancedSubscriber history, not a state a get returns
    assert not [k for k in got if keys.parse(k)[0].name == "rssi"], sorted(got)
    # a narrower selector gets only what it names
    assert set(stranger_get(bus.endpoint, keys.estimate_all(site="gcs"))) == {keys.estimate("7", 0, "gcs")}
    assert stranger_get(bus.endpoint, keys.estimate_all(site="onboard")) == {}
    assert est.stop() == 0
    # the estimator is gone: its answers went with it (nothing stale is served), the operator's calibration stays
    assert set(stranger_get(bus.endpoint, "rssiloc/**")) == {keys.calibration("7", 0)}

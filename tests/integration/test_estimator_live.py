"""The live estimator over real Zenoh: a calibration published after start, two sites side by side on one bus."""

from __future__ import annotations

import json

import pytest

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Estimate
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.geo.frame import geodesic_distance_m
from tests.harness import LocalBus, Waiter, wait_until
from tests.support.synthetic import flight

N = 200


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_late_calibration_and_two_sites(bus: LocalBus) -> None:
    gcs = bus.start("est-gcs", "rssiloc.services.estimator", "--site", "gcs", "--method", "svd,paper",
                    "--log-level", "DEBUG")
    onboard = bus.start("est-onboard", "rssiloc.services.estimator", "--site", "onboard", "--method", "svd")
    bus.wait_alive("estimator", 2, timeout=30, proc=gcs)
    estimates = Waiter()
    pub = Bus(bus.session)
    pub.subscribe(keys.estimate_all(), Estimate, estimates)
    got: list[tuple[str, Estimate]] = estimates.items
    f = flight(40.806, 29.359, n=N)
    for s in f.samples(vehicle="7"):
        pub.publish(keys.rssi("7", 0), s)
    # every sample is kept while no calibration exists: the estimators say they wait, and publish nothing
    wait_until(lambda: "waiting for a calibration" in gcs.log() and "waiting for a calibration" in onboard.log(),
               30, "estimators did not report waiting")
    with estimates.cond:
        assert got == []
    # the calibration comes late, by hand: `rssiloc calibrate` (AdvancedPublisher with a cache)
    cal = bus.start("calibrate", "rssiloc.services.estimator.calibrate", "--channel", "0", "--p0", "-40", "--d0", "100",
                    "--n", "2", "--vehicle", "7", "--json")
    assert cal.popen.wait(30) == 0, cal.log()
    assert "a subscriber matched" in cal.log()
    printed = json.loads(next(ln for ln in cal.log().splitlines() if ln.startswith("{")))  # --json: what went out
    assert printed["key"] == keys.calibration("7", 0) and printed["matched"] is True
    assert (printed["calibration"]["p0_dbm"], printed["calibration"]["n"], printed["calibration"]["source"]) == \
           (-40.0, 2.0, "manual")

    def complete() -> bool:
        final = {(e.site, e.method) for _k, e in got if e.n_samples == N}
        return final >= {("gcs", "svd"), ("gcs", "paper"), ("onboard", "svd")}

    assert estimates.wait(complete, 30), f"no final estimates; got {got}\n{gcs.log()}\n{onboard.log()}"
    with estimates.cond:
        final = {(e.site, e.method): e for _k, e in got if e.n_samples == N}
        for key, e in got:
            assert key == keys.estimate("7", 0, e.site)  # each site on its own key: no interference
            assert e.calibration_source == "manual" and e.p0_dbm == -40.0 and e.n == 2.0
    a, b = final[("gcs", "svd")], final[("onboard", "svd")]
    assert (a.lat, a.lon, a.t_ns, a.iteration_error) == (b.lat, b.lon, b.t_ns, b.iteration_error)  # deterministic
    assert a.t_ns == int(f.t_ns[-1])  # source time of the newest sample used
    for e in final.values():
        err = float(geodesic_distance_m(e.lat, e.lon, f.tx_lat, f.tx_lon))
        assert err < (5.0 if e.method == "svd" else 40.0), (e, err)
    assert gcs.stop() == 0 and onboard.stop() == 0

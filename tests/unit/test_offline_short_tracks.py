"""Offline, a file shorter than one iteration gets its estimate from all its readings (issue 23: a team's 40
per-stop averages printed no estimate; one live iteration is 50 readings)."""

from __future__ import annotations

import numpy as np
import pytest

from rssiloc.schemas.messages import Estimate
from rssiloc.services.estimator.engine import MIN_SHORT_TRACK, EngineConfig, Estimator
from rssiloc.services.runtime.geo.frame import haversine_m
from tests.support.synthetic import flight


def finished(n: int, methods: tuple[str, ...] = ("ml", "svd", "paper")) -> list[Estimate]:
    f = flight(40.80, 29.36, n=n, sigma_db=2.0, seed=3, side_m=800.0)
    eng = Estimator(EngineConfig(methods=methods, every=50))
    for s in f.samples():
        assert not eng.on_sample(s).estimates  # live: no iteration before the 50th reading, as always
    return eng.finish().estimates


@pytest.mark.timeout(60)
def test_forty_readings_get_an_ml_estimate_from_all_of_them() -> None:
    ests = finished(40, ("ml",))
    assert len(ests) == 1
    e = ests[0]
    assert e.method == "ml" and e.n_samples == 40 and e.iteration == 1
    assert e.radius95_m is not None and np.isfinite(e.radius95_m)
    # 40 readings over an 800 m survey with 2 dB shadowing: well within the survey, seeded
    assert haversine_m(e.lat, e.lon, 40.80, 29.36) < 100.0


@pytest.mark.timeout(60)
def test_paper_keeps_its_iteration_rule_and_too_few_readings_get_none() -> None:
    assert {e.method for e in finished(40)} == {"ml"}  # svd/paper wait for a calibration; paper needs iterations
    assert finished(MIN_SHORT_TRACK - 1, ("ml",)) == []

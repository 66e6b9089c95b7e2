"""The engine's method table (issue 13 item 6): one table, one result type, svd computed once per iteration and
reused as ml's start; and the engine's estimates unchanged by the refactor (digests computed before it)."""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from rssiloc.schemas.messages import Calibration, Estimate
from rssiloc.services.estimator import engine
from rssiloc.services.estimator.engine import (
    METHOD_TABLE,
    METHODS,
    EngineConfig,
    Estimator,
    FixedCalibration,
)
from tests.support.synthetic import flight

# computed on commit 5663662 (the if/elif chain, svd computed twice): methods, fixed calibration, attitude ->
# (digest of every estimate but its compute time, count); re-pinned by issue 14 (ml's start grid on a subset, ml's
# own Huber LM solver): against the pins before it every estimate moved <= 0.7 m and its r95 <= 3.6% (early
# iterations whose Huber cost is flat: the solver ends lower than scipy's trf), the ambiguity flags unchanged; and
# again when radius_for became the exact circle_radius (brentq's xtol had left every r95 ~1e-7 off; no other field)
PINNED = [
    (("ml", "svd", "paper", "paper-rms"), FixedCalibration(-40.0, 1.0, 2.0), False, "0de6ddde2e679642", 28),
    (("ml", "svd"), None, True, "d0d634cd0ef75f8f", 8),
    (("ml", "svd", "paper"), FixedCalibration(-42.0, 1.0, 2.2), True, "a5c24121133d32ad", 21),
]


def digest(ests: Sequence[Estimate]) -> str:
    h = hashlib.sha256()
    for e in ests:
        h.update(repr((e.t_ns, e.method, e.lat, e.lon, e.n_samples, e.iteration, e.iteration_error, e.n_nodes,
                       e.p0_dbm, e.d0_m, e.n, e.calibration_source, e.cov_ee_m2, e.cov_en_m2, e.cov_nn_m2,
                       e.radius95_m, e.ambiguous, e.mirror_lat, e.mirror_lon)).encode())
    return h.hexdigest()[:16]


def run(methods: tuple[str, ...], fixed: FixedCalibration | None, attitude: bool) -> list[Estimate]:
    f = flight(40.80, 29.36, n=600, sigma_db=4.0, seed=5)
    eng = Estimator(EngineConfig(methods=methods, every=100, fixed=fixed))
    ests: list[Estimate] = []
    for s in f.samples(attitude=attitude):
        ests += eng.on_sample(s).estimates
    # a late calibration replays the iterations so far with it
    ests += eng.on_calibration(Calibration(0, "1", 0, -41.0, 1.0, 2.1, 3.0, 50, "first-loiter")).estimates
    return ests


@pytest.mark.timeout(60)
@pytest.mark.parametrize(("methods", "fixed", "attitude", "want", "count"), PINNED)
def test_estimates_unchanged_by_the_method_table(methods: tuple[str, ...], fixed: FixedCalibration | None,
                                                 attitude: bool, want: str, count: int) -> None:
    ests = run(methods, fixed, attitude)
    assert len(ests) == count
    assert digest(ests) == want


def test_the_table_is_the_method_list() -> None:
    assert METHODS == tuple(METHOD_TABLE) == ("ml", "svd", "paper", "paper-rms")
    assert [m for m, s in METHOD_TABLE.items() if not s.needs_calibration] == ["ml"]
    assert [m for m, s in METHOD_TABLE.items() if s.keeps_history] == ["paper", "paper-rms"]


@pytest.mark.timeout(60)
def test_svd_is_computed_once_per_iteration_and_is_mls_start(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    starts: list[object] = []
    real_svd, real_ml = engine.svd_estimate, engine.ml_estimate

    # Any: pass-through spies, called as the engine calls the real functions
    def counting_svd(*a: Any, **k: Any) -> Any:
        calls.append(1)
        return real_svd(*a, **k)

    def spying_ml(*a: Any, **k: Any) -> Any:
        starts.append(k["starts"])
        return real_ml(*a, **k)

    monkeypatch.setattr(engine, "svd_estimate", counting_svd)
    monkeypatch.setattr(engine, "ml_estimate", spying_ml)
    f = flight(40.80, 29.36, n=300, sigma_db=2.0, seed=1)
    eng = Estimator(EngineConfig(methods=("ml", "svd"), every=100, fixed=FixedCalibration(-40.0, 100.0, 2.0)))
    ests: list[Estimate] = []
    for s in f.samples():
        ests += eng.on_sample(s).estimates
    assert len(calls) == 3  # three iterations, one svd each (it was two: svd's own and ml's start)
    svd = {e.n_samples: e for e in ests if e.method == "svd"}
    assert sorted(svd) == [100, 200, 300]
    assert len(starts) == 3 and all(isinstance(s, list) and len(s) == 1 for s in starts)
    # ml's start is the svd solution that was published
    assert eng.channels[("1", 0)].track.frame is not None
    sx, sy = starts[-1][0]  # type: ignore[index]
    lat, lon = eng.channels[("1", 0)].track.frame.to_geodetic([sx], [sy])
    assert np.isclose(lat[0], svd[300].lat) and np.isclose(lon[0], svd[300].lon)

"""The engine's method table: one table, one result type, svd computed once per iteration and
reused as ml's start; and the engine's estimates unchanged by the refactor (digests computed before it)."""

from __future__ import annotations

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
from tests.support.pinned import check_pinned
from tests.support.synthetic import flight

# pinned on commit 5663662 (the if/elif chain, svd computed twice); re-pinned by issue 14 (ml's own Huber LM solver:
# every estimate moved <= 0.7 m, r95 <= 3.6%) and when radius_for became the exact circle_radius. Compared within
# tolerances (tests/support/pinned.py): exact float hashes differed across CPUs and BLAS kernels.
PINNED = [
    ("engine_all_methods_fixed", ("ml", "svd", "paper", "paper-rms"), FixedCalibration(-40.0, 1.0, 2.0), False, 28),
    ("engine_ml_svd_attitude", ("ml", "svd"), None, True, 8),
    ("engine_three_methods_attitude", ("ml", "svd", "paper"), FixedCalibration(-42.0, 1.0, 2.2), True, 21),
]
# (rtol, atol) per field: positions to ~0.1 m (1e-6 deg), spreads to 0.1%; counts, times and flags exactly
TOLERANCE = {"lat": (0.0, 1e-6), "lon": (0.0, 1e-6), "mirror_lat": (0.0, 1e-6), "mirror_lon": (0.0, 1e-6),
             "iteration_error": (1e-3, 0.05), "radius95_m": (1e-3, 0.01), "cov_ee_m2": (1e-3, 0.01),
             "cov_en_m2": (1e-3, 0.01), "cov_nn_m2": (1e-3, 0.01), "p0_dbm": (1e-5, 1e-4), "n": (1e-5, 1e-5),
             "d0_m": (0.0, 1e-9), "t_s": (0.0, 0.0), "n_samples": (0.0, 0.0), "iteration": (0.0, 0.0),
             "n_nodes": (0.0, 0.0), "ambiguous": (0.0, 0.0)}


def columns(ests: Sequence[Estimate]) -> dict[str, list[Any]]:
    """Every field but the compute time, as numbers (None as NaN; t_ns as seconds after the first estimate)."""
    def num(x: float | None) -> float:
        return float("nan") if x is None else float(x)

    t0 = min(e.t_ns for e in ests)
    return {"t_s": [(e.t_ns - t0) / 1e9 for e in ests],
            "lat": [e.lat for e in ests], "lon": [e.lon for e in ests],
            "n_samples": [e.n_samples for e in ests], "iteration": [e.iteration for e in ests],
            "iteration_error": [num(e.iteration_error) for e in ests], "n_nodes": [num(e.n_nodes) for e in ests],
            "p0_dbm": [num(e.p0_dbm) for e in ests], "d0_m": [num(e.d0_m) for e in ests], "n": [num(e.n) for e in ests],
            "calibration_source": [e.calibration_source for e in ests], "method": [e.method for e in ests],
            "cov_ee_m2": [num(e.cov_ee_m2) for e in ests], "cov_en_m2": [num(e.cov_en_m2) for e in ests],
            "cov_nn_m2": [num(e.cov_nn_m2) for e in ests], "radius95_m": [num(e.radius95_m) for e in ests],
            "ambiguous": [float(e.ambiguous) for e in ests],
            "mirror_lat": [num(e.mirror_lat) for e in ests], "mirror_lon": [num(e.mirror_lon) for e in ests]}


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
@pytest.mark.parametrize(("pin", "methods", "fixed", "attitude", "count"), PINNED)
def test_estimates_unchanged_by_the_method_table(pin: str, methods: tuple[str, ...], fixed: FixedCalibration | None,
                                                 attitude: bool, count: int) -> None:
    ests = run(methods, fixed, attitude)
    assert len(ests) == count
    check_pinned(pin, columns(ests), tolerance=TOLERANCE)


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

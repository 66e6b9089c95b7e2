"""ml's modules: a subpackage with one concept per module behind the old import, a Problem that is a
pure value (no fit changes it or leaks into the next), the attitude's pattern prior explicit, limits as arguments."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rssiloc.services.estimator import ml
from rssiloc.services.estimator.ml import FitOptions, MLSolution, Prior, Readings, ml_estimate, weak_prior
from rssiloc.services.estimator.ml.prepare import prepare
from rssiloc.services.estimator.ml.prior import ATT_GAIN_SD, pattern_prior
from rssiloc.services.runtime.geo.frame import LocalFrame
from tests.support.synthetic import flight

pytestmark = pytest.mark.timeout(60)
TX = (40.80, 29.36)
Inputs = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]  # x, y, dz, rssi, attitude


def _inputs(seed: int, attitude: bool = False) -> Inputs:
    f = flight(*TX, n=400, sigma_db=4.0, seed=seed)
    x, y = LocalFrame(*TX).to_local(f.lat, f.lon)
    att = np.column_stack((np.zeros(x.size), np.zeros(x.size), np.arctan2(np.gradient(x), np.gradient(y))))
    return (x, y, f.rel_alt_m, f.rssi_dbm, att if attitude else None)


def _fit(inp: Inputs) -> MLSolution:
    x, y, dz, r, att = inp
    return ml_estimate(Readings(x, y, dz, r, attitude_rad=att, sample_interval_s=1.0), weak_prior())


def _same(a: MLSolution, b: MLSolution) -> bool:
    """Every field bit-equal (arrays and floats by value, NaN equal to NaN; None and flags by identity)."""
    def eq(u: object, v: object) -> bool:
        if u is None or v is None or isinstance(u, bool):
            return u is v
        return bool(np.array_equal(np.asarray(u), np.asarray(v), equal_nan=True))

    return all(eq(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(MLSolution))


def test_the_package_keeps_the_old_import() -> None:
    assert ml.ml_estimate is ml_estimate and ml.Prior is Prior and ml.weak_prior is weak_prior
    assert ml.MLSolution is MLSolution


def test_a_fit_leaks_nothing_into_the_next() -> None:
    a, b = _inputs(1), _inputs(2, attitude=True)
    first = _fit(a)
    _fit(b)  # another fit in between, with the attitude's pattern and its prior
    again = _fit(a)
    assert _same(first, again)
    assert not first.attitude_pattern and _fit(b).attitude_pattern


def test_the_problem_is_a_value_and_the_pattern_prior_explicit() -> None:
    x, y, dz, r, att = _inputs(3, attitude=True)
    prior = weak_prior()
    pb = prepare(Readings(x, y, dz, r, att), prior, 100.0)[0]
    assert pb.prior == pattern_prior(prior, True) == dataclasses.replace(prior, tilt=1.0, tilt_sd=ATT_GAIN_SD)
    assert pattern_prior(prior, False) is prior
    with pytest.raises(dataclasses.FrozenInstanceError):
        pb.scale = 2.0  # type: ignore[misc]  # the point: a read-only field, and assigning it raises
    scaled = pb.with_scale(2.0).with_phi(0.5)
    assert (pb.scale, float(pb.phi_i.max(initial=0.0))) == (1.0, 0.0)
    assert scaled.scale == 2.0 and scaled.phi_i.size == pb.step.size and np.all(scaled.phi_i > 0)
    th = np.array([10.0, -20.0, -40.0, 2.0, 1.0])
    assert np.array_equal(pb.residuals(th)[0], prepare(Readings(x, y, dz, r, att), prior, 100.0)[0].residuals(th)[0])


def test_the_fits_limits_are_arguments_not_module_state() -> None:
    x, y, dz, r, _ = _inputs(4)
    whole = ml_estimate(Readings(x, y, dz, r, sample_interval_s=1.0), weak_prior())
    thin = ml_estimate(Readings(x, y, dz, r, sample_interval_s=1.0), weak_prior(), FitOptions(max_samples=200))
    assert thin.n_used <= 200 < whole.n_used
    assert _same(whole, ml_estimate(Readings(x, y, dz, r, sample_interval_s=1.0), weak_prior()))  # nothing stuck at 200

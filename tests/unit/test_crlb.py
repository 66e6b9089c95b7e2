"""The Cramér-Rao bound: closed form without correlation, monotone in correlation, and a seeded Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

from rssiloc.services.estimator.crlb import (
    ReadingErrors,
    bound_median_error_m,
    bound_rms_error_m,
    fading_max_std_db,
    fisher_information,
    position_bound,
)
from rssiloc.services.estimator.ml import Readings, ml_estimate, weak_prior
from rssiloc.services.estimator.pathloss import distance_to_rssi
from tests.support.synthetic import lawnmower_xy


def geometry(n: int = 300) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x, y = lawnmower_xy(n, 1200.0, legs=6)
    return x + 80.0, y - 60.0, np.full(n, 100.0)


def test_uncorrelated_bound_is_the_least_squares_covariance() -> None:
    x, y, dz = geometry()
    sigma = 3.0
    fim = fisher_information(x, y, dz, (0.0, 0.0), 2.0, 100.0, ReadingErrors(0.0, 1e-6, sigma))
    d2 = x * x + y * y + dz * dz
    k = 20.0 / np.log(10.0) / d2  # d mean / d tx_x = 10 n / ln10 * (x_i - tx) / d^2, tx = 0
    jac = np.column_stack((k * x, k * y, np.ones_like(x)))
    assert fim == pytest.approx(jac.T @ jac / sigma**2, rel=1e-9)


def test_correlated_shadowing_raises_the_bound() -> None:
    x, y, dz = geometry()
    rms = [bound_rms_error_m(position_bound(fisher_information(x, y, dz, (0.0, 0.0), 2.0, 100.0,
                                                               ReadingErrors(3.0, c, 1.0))))
           for c in (1.0, 30.0, 100.0)]
    assert rms[0] < rms[1] < rms[2]
    assert bound_median_error_m(np.eye(2)) == pytest.approx(np.sqrt(2 * np.log(2)), rel=1e-5)


def test_fading_max_std_shrinks_with_k() -> None:
    assert fading_max_std_db(3.0) > fading_max_std_db(15.0) > 0.3


def test_ml_is_near_efficient_on_iid_shadowing() -> None:
    """20 seeded runs, iid 3 dB: ml's RMS error within [0.8, 1.6] x the bound (n known in the bound, fitted by ml;
    20 runs give the RMS to about +-16%)."""
    x, y, dz = geometry(300)
    errors = ReadingErrors(0.0, 1e-6, 3.0)
    bound = bound_rms_error_m(position_bound(fisher_information(x, y, dz, (0.0, 0.0), 2.0, 100.0, errors)))
    mean = distance_to_rssi(np.sqrt(x * x + y * y + dz * dz), -40.0, 100.0, 2.0)
    errs = []
    for seed in range(20):
        r = mean + np.random.default_rng(seed).normal(0.0, 3.0, x.size)
        s = ml_estimate(Readings(x, y, dz, r), weak_prior())
        errs.append(s.x**2 + s.y**2)
    ratio = float(np.sqrt(np.mean(errs))) / bound
    assert 0.8 < ratio < 1.6

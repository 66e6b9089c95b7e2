"""Issue 14 (ml's speed): the pieces that made ml faster keep its numbers. The Huber Levenberg-Marquardt solver
reaches scipy's optimum and cost; the covariance's one-key cell ids equal the row-wise ones; Problem.thinned is a
pure strided subset; the start grid's and pass 1's subsets leave the estimate where the full data put it."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from rssiloc.services.estimator.ml import FitOptions, Readings, ml_estimate, weak_prior
from rssiloc.services.estimator.ml.covariance import block_ids
from rssiloc.services.estimator.ml.prepare import prepare
from rssiloc.services.estimator.ml.problem import Problem
from rssiloc.services.estimator.ml.solver import huber_cost, huber_lm
from rssiloc.services.estimator.pathloss import distance_to_rssi
from tests.support.synthetic import lawnmower_xy


def survey(n: int, seed: int, sigma: float = 4.0) -> tuple[np.ndarray, ...]:
    x, y = lawnmower_xy(n, 1500.0)
    x, y = x + 120.0, y - 80.0
    dz = np.full(n, 100.0)
    r = distance_to_rssi(np.sqrt(x * x + y * y + dz * dz), -40.0, 100.0, 2.0)
    return x, y, dz, r + np.random.default_rng(seed).normal(0.0, sigma, n)


def problem(n: int = 1200, seed: int = 0, sigma: float = 4.0) -> Problem:
    x, y, dz, r = survey(n, seed, sigma)
    return prepare(Readings(x, y, dz, r), weak_prior(), 1.0)[0].with_scale(sigma)


@pytest.mark.timeout(30)
def test_huber_cost_is_scipys() -> None:
    e = np.random.default_rng(1).standard_t(2, 500) * 3.0
    fit = least_squares(lambda th: e - th[0], np.array([0.0]), loss="huber", f_scale=2.5, max_nfev=1)
    assert huber_cost(fit.fun, 2.5) == pytest.approx(fit.cost, rel=1e-12)


@pytest.mark.timeout(30)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_solver_reaches_scipys_optimum_from_a_start_in_the_basin(seed: int) -> None:
    pb = problem(seed=seed)
    start = np.array([60.0, -40.0, 3.0, 2.2, 0.0])  # ~70 m and 3 dB off the truth (0, 0, 0 dBm at 1 m, 2, 0)
    c = 1.5 * pb.scale
    th, cost, nfev = huber_lm(pb.residuals, start, c)
    ref = least_squares(lambda t: pb.residuals(t)[0], start, jac=lambda t: pb.residuals(t)[1], method="trf",
                        loss="huber", f_scale=c, x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=500)
    assert cost <= ref.cost * (1 + 1e-9)  # as low as scipy's at its tightest
    # the same point: the Huber cost is flat to ~1e-5 relative over ~0.3 m there, where scipy stops higher
    assert np.hypot(*(th[:2] - ref.x[:2])) < 1.0
    assert nfev < 100


@pytest.mark.timeout(30)
def test_cell_ids_equal_the_row_wise_unique() -> None:
    pb = problem()
    for cell in (3.0, 40.0, 333.0):
        keys = np.column_stack((np.floor(pb.x[pb.ex] / cell), np.floor(pb.y[pb.ex] / cell))).astype(np.int64)
        want = np.unique(keys, axis=0, return_inverse=True)[1].reshape(-1)
        assert np.array_equal(block_ids(pb, cell), want)


@pytest.mark.timeout(30)
def test_thinned_is_a_pure_strided_subset() -> None:
    pb = problem(1200)
    t = pb.thinned(500)
    assert t.x.size == 400 and np.array_equal(t.x, pb.x[::3]) and np.array_equal(t.r, pb.r[::3])
    assert t.scale == pb.scale and t.prior == pb.prior
    assert np.array_equal(pb.thinned(500).residuals(np.array([0.0, 0.0, -40.0, 2.0, 0.0]))[0],
                          t.residuals(np.array([0.0, 0.0, -40.0, 2.0, 0.0]))[0])  # same input, same output
    assert pb.thinned(5000) is pb


@pytest.mark.timeout(60)
@pytest.mark.parametrize("seed", [3, 4])
def test_the_subsets_leave_the_estimate_where_the_full_data_put_it(seed: int) -> None:
    x, y, dz, r = survey(4000, seed)
    fast = ml_estimate(Readings(x, y, dz, r), weak_prior(), FitOptions(d0_m=1.0, estimate_lag=False))
    full = ml_estimate(Readings(x, y, dz, r), weak_prior(),
                       FitOptions(d0_m=1.0, estimate_lag=False, start_grid_samples=10**9, pass1_max_samples=10**9))
    assert np.hypot(fast.x - full.x, fast.y - full.y) < 0.05 * full.radius95_m
    assert fast.radius95_m == pytest.approx(full.radius95_m, rel=0.02)

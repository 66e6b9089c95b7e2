"""expected_information against a brute-force Monte Carlo on small cases.

Each draw: the prior's pseudo-observations m ~ N(theta, prior_info^-1) (the samples so far, summarised), K noisy
readings at the candidate's positions (independent, or exponentially correlated along the path: simulated by the
Cholesky factor of the dense correlation, never by the function's own AR(1) whitening), and a least-squares fit
(scipy least_squares, analytic Jacobian) of the position with the prior as pseudo-observations. The empirical
covariance of the fitted positions over DRAWS draws must match the predicted posterior covariance: determinant within
DET_TOL and both eigenvalues of pred^-1/2 emp pred^-1/2 within EIG_TOL of 1. High-SNR geometries (posterior sd a
few % of the range), so the linearisation holds; seeded, so the figures are fixed.

Tolerance: with 2,000 draws the determinant of a 2-D sample covariance has a relative sd of ~sqrt(4 / 2000) = 4.5%
and each whitened eigenvalue ~3.2%; 15% and 12% leave >3 sd for the sampling noise plus the linearisation's bias.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from rssiloc.services.runtime.information import (
    Solution,
    expected_information,
    prior_information,
    reading_information,
)

DRAWS = 2000
DET_TOL = 0.15
EIG_TOL = 0.12
LN10 = float(np.log(10.0))


def mean_and_jac(th: np.ndarray, cand: np.ndarray, d0: float, pattern: bool) -> tuple[np.ndarray, np.ndarray]:
    """The model written out again, independently of the module: mean rssi (K,) and d mean / d theta (K, p)."""
    dx, dy, dz = cand[:, 0] - th[0], cand[:, 1] - th[1], cand[:, 2]
    h2 = dx * dx + dy * dy
    d2 = h2 + dz * dz
    mu = th[2] - 5.0 * th[3] * np.log10(d2 / d0**2)
    jx, jy = 10.0 * th[3] / LN10 * dx / d2, 10.0 * th[3] / LN10 * dy / d2
    cols = [jx, jy, np.ones_like(d2), -5.0 * np.log10(d2 / d0**2)]
    if pattern:  # tilt * 10 log10(h2 / d2), h2 / d2 well above the floor here
        q = 10.0 * np.log10(h2 / d2)
        mu = mu + th[4] * q
        kq = th[4] * 20.0 / LN10 * (1.0 / d2 - 1.0 / h2)
        cols[0], cols[1] = jx + kq * dx, jy + kq * dy
        cols.append(q)
    return mu, np.column_stack(cols)


def monte_carlo_cov(th: np.ndarray, cand: np.ndarray, sigma: float, corr_m: float, prior_info: np.ndarray,
                    d0: float, pattern: bool, seed: int) -> np.ndarray:
    """Empirical (2, 2) covariance of DRAWS fitted positions."""
    rng = np.random.default_rng(seed)
    k = cand.shape[0]
    s = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(cand, axis=0), axis=1))))  # path length, m
    corr = np.exp(-np.abs(s[:, None] - s[None, :]) / corr_m) if corr_m > 0 else np.eye(k)
    chol = np.linalg.cholesky(sigma**2 * corr)
    white = np.linalg.inv(chol)  # GLS whitening of the readings
    lp = np.linalg.cholesky(prior_info)  # prior residual L'(theta - m): its square is (theta - m)' P (theta - m)
    prior_chol_cov = np.linalg.cholesky(np.linalg.inv(prior_info))
    mu0 = mean_and_jac(th, cand, d0, pattern)[0]
    fits = np.empty((DRAWS, 2))
    for i in range(DRAWS):
        m = th + prior_chol_cov @ rng.standard_normal(th.size)
        y = mu0 + chol @ rng.standard_normal(k)

        def res(t: np.ndarray, m: np.ndarray = m, y: np.ndarray = y) -> np.ndarray:
            return np.concatenate((lp.T @ (t - m), white @ (y - mean_and_jac(t, cand, d0, pattern)[0])))

        def jac(t: np.ndarray) -> np.ndarray:
            return np.vstack((lp.T, -white @ mean_and_jac(t, cand, d0, pattern)[1]))

        fit = least_squares(res, m, jac=jac, method="lm", xtol=1e-12, ftol=1e-12)
        fits[i] = fit.x[:2]
    return np.cov(fits.T)


def check(pred: np.ndarray, emp: np.ndarray) -> None:
    det_ratio = np.linalg.det(emp) / np.linalg.det(pred)
    w = np.linalg.cholesky(np.linalg.inv(pred))  # pred^-1 = w w': w' emp w is identity when emp == pred
    eig = np.linalg.eigvalsh(w.T @ emp @ w)
    assert abs(det_ratio - 1.0) < DET_TOL, (det_ratio, eig)
    assert np.all(np.abs(eig - 1.0) < EIG_TOL), (det_ratio, eig)


def arc(n: int, radius_m: float, a0: float, a1: float, dz_m: float, cx: float = 0.0, cy: float = 0.0) -> np.ndarray:
    a = np.linspace(a0, a1, n)
    return np.column_stack((cx + radius_m * np.cos(a), cy + radius_m * np.sin(a), np.full(n, dz_m)))


@pytest.mark.timeout(120)
def test_independent_readings_on_an_arc() -> None:
    sol = Solution(x_m=30.0, y_m=-20.0, p0_dbm=-40.0, n=2.5, sigma_db=1.0, d0_m=100.0)
    cand = arc(12, 220.0, 0.2, 2.4, 90.0, cx=30.0, cy=-20.0)
    pinfo = prior_information(np.array([[150.0, 40.0], [40.0, 90.0]]), 2.0, 0.2)
    pred = expected_information(cand[None], sol, pinfo).cov_xy[0]
    th = np.array([sol.x_m, sol.y_m, sol.p0_dbm, sol.n])
    emp = monte_carlo_cov(th, cand, sol.sigma_db, 0.0, pinfo, sol.d0_m, False, seed=1)
    check(pred, emp)
    # the readings must matter here, or the test would only check the prior
    assert np.linalg.det(pred) < 0.5 * np.linalg.det(np.linalg.inv(pinfo)[:2, :2])
    # and so must marginalising P0 and n: taken as known, the prediction would be far too small for the fits
    known = np.linalg.inv((reading_information(cand[None], sol)[0] + pinfo)[:2, :2])
    assert np.linalg.det(known) < 0.6 * np.linalg.det(pred)


@pytest.mark.timeout(120)
def test_correlated_readings_on_a_bent_path() -> None:
    """An L-shaped path of 14 readings 25 m apart, shadowing correlated over 60 m: the dense exp(-s / D)
    covariance in the simulation and the fit, the AR(1) chain in the function."""
    sol = Solution(x_m=0.0, y_m=0.0, p0_dbm=-45.0, n=2.2, sigma_db=1.0, d0_m=100.0, corr_m=60.0)
    leg1 = np.column_stack((np.linspace(-150.0, 0.0, 7), np.full(7, 140.0), np.full(7, 80.0)))
    leg2 = np.column_stack((np.full(7, 25.0), np.linspace(140.0, -10.0, 7), np.full(7, 80.0)))
    leg2[:, 0] += np.linspace(0.0, 150.0, 7)
    cand = np.vstack((leg1, leg2))
    pinfo = prior_information(np.array([[200.0, -30.0], [-30.0, 120.0]]), 3.0, 0.3)
    pred = expected_information(cand[None], sol, pinfo).cov_xy[0]
    th = np.array([sol.x_m, sol.y_m, sol.p0_dbm, sol.n])
    emp = monte_carlo_cov(th, cand, sol.sigma_db, sol.corr_m, pinfo, sol.d0_m, False, seed=2)
    check(pred, emp)
    # and the correlation matters: the same readings taken as independent predict clearly less variance
    indep = expected_information(cand[None], Solution(0.0, 0.0, -45.0, 2.2, 1.0), pinfo).cov_xy[0]
    assert np.linalg.det(indep) < 0.85 * np.linalg.det(pred)


@pytest.mark.timeout(120)
def test_elevation_pattern_term_with_its_position_derivative() -> None:
    """p = 5 (tilt free, prior sd 0.5) with the pattern's position derivative in the simulated model: the
    prediction with pattern_locates=True is the fit's covariance."""
    sol = Solution(x_m=0.0, y_m=0.0, p0_dbm=-40.0, n=2.0, sigma_db=1.0, d0_m=100.0, tilt=1.0)
    cand = arc(12, 150.0, -0.5, 2.0, 120.0)
    cand[:, 0] += np.linspace(0.0, 80.0, 12)  # radii 150-230 m: the elevation (and so the pattern) varies
    pinfo = prior_information(np.array([[120.0, 0.0], [0.0, 120.0]]), 2.0, 0.2, tilt_sd=0.5)
    pred = expected_information(cand[None], sol, pinfo, pattern_locates=True).cov_xy[0]
    th = np.array([sol.x_m, sol.y_m, sol.p0_dbm, sol.n, sol.tilt])
    emp = monte_carlo_cov(th, cand, sol.sigma_db, 0.0, pinfo, sol.d0_m, True, seed=3)
    check(pred, emp)

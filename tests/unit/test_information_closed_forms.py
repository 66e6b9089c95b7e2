"""expected_information's closed forms: a symmetric geometry's analytic information, more readings never less, nearer
readings more in the far field (exactly 1/s^2 under a homothety at dz = 0), the estimator's own CRLB and dense GLS,
the 95% radius as ml reports it, NaN padding, shapes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from rssiloc.services.estimator.crlb import ReadingErrors, fisher_information
from rssiloc.services.estimator.ml import Readings, ml_estimate, weak_prior
from rssiloc.services.estimator.ml.uncertainty import radius_for
from rssiloc.services.estimator.pathloss import distance_to_rssi
from rssiloc.services.runtime.information import (
    Solution,
    circle_radius,
    expected_information,
    prior_information,
    reading_information,
)
from tests.support.synthetic import lawnmower_xy

LN10 = float(np.log(10.0))
Q95 = -2.0 * np.log(0.05)  # an isotropic N(0, s^2 I)'s 95% circle: r^2 = Q95 s^2
FREE = 1e8  # m^2: a prior position covariance that carries no information


def circle(k: int, radius_m: float, dz_m: float, cx: float = 0.0, cy: float = 0.0, a0: float = 0.3) -> np.ndarray:
    a = a0 + 2.0 * np.pi * np.arange(k) / k
    return np.column_stack((cx + radius_m * np.cos(a), cy + radius_m * np.sin(a), np.full(k, dz_m)))


def random_paths(rng: np.random.Generator, c: int, k: int, spread_m: float = 600.0) -> np.ndarray:
    """C random-walk paths of K readings, 20-60 m steps, 60-150 m above the transmitter."""
    start = rng.uniform(-spread_m, spread_m, (c, 1, 2))
    steps = rng.uniform(20.0, 60.0, (c, k, 1)) * np.exp(1j * rng.uniform(0, 2 * np.pi, (c, k)))[..., None]
    xy = start + np.cumsum(np.concatenate((steps.real, steps.imag), axis=-1), axis=1)
    return np.concatenate((xy, rng.uniform(60.0, 150.0, (c, 1, 1)) * np.ones((c, k, 1))), axis=-1)


def schur_xy(f: np.ndarray) -> np.ndarray:
    """The position block's Schur complement of a (..., p, p) information: P0, n (, tilt) marginalised."""
    a, b, d = f[..., :2, :2], f[..., :2, 2:], f[..., 2:, 2:]
    return np.asarray(a - b @ np.linalg.solve(d, np.swapaxes(b, -1, -2)))


@pytest.mark.parametrize("p0_sd", [1e-6, 100.0])  # P0, n pinned by calibration, or practically free
def test_a_circle_about_the_transmitter_has_the_analytic_information(p0_sd: float) -> None:
    """K equally spaced readings on a circle of horizontal radius R at height dz: each reading's position gradient
    is a (cos t, sin t), a = 10 n / ln10 * R / (R^2 + dz^2), so F_xy = K a^2 / (2 sigma^2) I; the P0 and n columns
    are constant on the circle, orthogonal to the position's, so marginalising them changes nothing."""
    k, r, dz, n, sigma = 12, 300.0, 100.0, 2.4, 3.0
    sol = Solution(40.0, -70.0, -45.0, n, sigma)
    cand = circle(k, r, dz, 40.0, -70.0)
    prior_cov = np.diag([FREE, FREE])
    out = expected_information(cand[None], sol, prior_information(prior_cov, p0_sd, p0_sd))
    a = 10.0 * n / LN10 * r / (r * r + dz * dz)
    f = k * a * a / (2.0 * sigma**2) + 1.0 / FREE
    np.testing.assert_allclose(out.info_xy[0], f * np.eye(2), rtol=1e-7, atol=1e-9 * f)
    np.testing.assert_allclose(out.cov_xy[0], np.eye(2) / f, rtol=1e-7, atol=1e-9 / f)
    np.testing.assert_allclose(out.det_cov_m4[0], f**-2, rtol=1e-7)
    np.testing.assert_allclose(out.radius95_m[0], np.sqrt(Q95 / f), rtol=1e-9)
    np.testing.assert_allclose(out.logdet_gain[0], 2.0 * np.log(f * FREE), rtol=1e-7)
    np.testing.assert_allclose(out.prior_radius95_m, np.sqrt(Q95 * FREE), rtol=1e-9)


def test_on_a_circle_the_information_peaks_at_a_radius_equal_to_the_height() -> None:
    """a(R) = R / (R^2 + dz^2) is largest at R = dz: overhead the range does not change with position (near field),
    far out the gradient falls as 1/R (far field)."""
    dz = 120.0
    radii = np.linspace(20.0, 600.0, 581)
    cand = np.stack([circle(8, r, dz) for r in radii])
    f = reading_information(cand, Solution(0.0, 0.0, -40.0, 2.0, 4.0))
    # the P0 and n columns are constant on a circle (collinear, their block singular), orthogonal to the position's
    assert np.all(np.abs(f[:, :2, 2:]) <= 1e-9 * np.abs(f[:, 2:, 2:]))
    best = radii[int(np.argmax(np.linalg.det(f[:, :2, :2])))]
    assert abs(best - dz) <= 1.0


def test_more_readings_never_reduce_information() -> None:
    """A path's prefixes (the rest as NaN padding) in Loewner order: info(K) - info(K') PSD for K' < K, the gain never
    negative; independent and correlated shadowing, 60 random paths each."""
    rng = np.random.default_rng(7)
    k = 20
    paths = random_paths(rng, 60, k)
    pinfo = prior_information(np.array([[900.0, 120.0], [120.0, 400.0]]), 4.0, 0.4)
    for corr in (0.0, 80.0):
        sol = Solution(0.0, 0.0, -40.0, 2.2, 4.0, corr_m=corr)
        prev = None
        for kk in range(0, k + 1, 2):
            cand = paths.copy()
            cand[:, kk:] = np.nan
            out = expected_information(cand, sol, pinfo)
            assert np.all(out.logdet_gain >= -1e-12)
            if prev is not None:
                diff = out.info_xy - prev.info_xy
                scale = np.linalg.norm(out.info_xy, axis=(1, 2))
                assert np.all(np.linalg.eigvalsh(diff) >= -1e-9 * scale[:, None])
                assert np.all(out.logdet_gain >= prev.logdet_gain - 1e-12)
                assert np.all(out.radius95_m <= prev.radius95_m * (1.0 + 1e-9))
            prev = out
        assert np.all(prev is not None and prev.logdet_gain > 0.0)


def test_nan_padding_is_the_shorter_path() -> None:
    rng = np.random.default_rng(3)
    path = random_paths(rng, 1, 12)
    padded = np.concatenate((path, np.full((1, 5, 3), np.nan)), axis=1)
    pinfo = prior_information(np.diag([500.0, 500.0]), 3.0, 0.3)
    for corr in (0.0, 50.0):
        sol = Solution(10.0, 5.0, -40.0, 2.0, 3.0, corr_m=corr)
        a, b = expected_information(path, sol, pinfo), expected_information(padded, sol, pinfo)
        np.testing.assert_allclose(a.cov_xy, b.cov_xy, rtol=1e-12)


def test_homothety_about_the_transmitter_scales_information_by_one_over_s_squared_at_dz_zero() -> None:
    """At dz = 0 every position gradient scales as 1/s when the path is scaled by s about the transmitter, and the
    n column only shifts by a constant (-10 log10 s), which P0 absorbs: the marginal F_xy is exactly F_xy / s^2."""
    rng = np.random.default_rng(11)
    paths = random_paths(rng, 30, 15, spread_m=900.0)
    paths[..., 2] = 0.0
    sol = Solution(0.0, 0.0, -40.0, 2.7, 4.0)
    f1 = schur_xy(reading_information(paths, sol))
    for s in (0.5, 0.8, 2.0):
        scaled = paths * np.array([s, s, 1.0])
        np.testing.assert_allclose(schur_xy(reading_information(scaled, sol)), f1 / s**2, rtol=1e-8,
                                   atol=1e-12 * np.abs(f1).max())


def test_nearer_readings_give_more_information_in_the_far_field() -> None:
    """The same path shape and count pulled toward the transmitter (s = 0.6), ranges >> height: more information in
    Loewner order, a smaller predicted radius, with a prior too."""
    rng = np.random.default_rng(5)
    paths = random_paths(rng, 40, 20, spread_m=400.0)
    paths[..., :2] += np.sign(paths[:, :1, :2]) * 1500.0  # 1.1-2.5 km out, 60-150 m up: far field
    paths[..., 2] = 100.0
    for corr in (0.0, 60.0):
        sol = Solution(0.0, 0.0, -40.0, 2.0, 4.0, corr_m=corr)
        pinfo = prior_information(np.diag([2500.0, 2500.0]), 3.0, 0.3)
        far = expected_information(paths, sol, pinfo)
        near = expected_information(paths * np.array([0.6, 0.6, 1.0]), sol, pinfo)
        assert np.all(np.linalg.eigvalsh(near.info_xy - far.info_xy) > 0.0)
        assert np.all(near.radius95_m < far.radius95_m)
        assert np.all(near.logdet_gain > far.logdet_gain)


def test_independent_readings_match_the_estimators_crlb() -> None:
    """crlb.fisher_information (dense, white noise only) over one path == reading_information's (4, 4)."""
    rng = np.random.default_rng(2)
    path = random_paths(rng, 1, 25)[0]
    sol = Solution(35.0, -60.0, -40.0, 2.3, 3.5)
    mine = reading_information(path[None], sol)[0]
    ref = fisher_information(path[:, 0], path[:, 1], path[:, 2], (sol.x_m, sol.y_m), sol.n, sol.d0_m,
                             ReadingErrors(0.0, 1e-6, sol.sigma_db), fit_n=True)
    np.testing.assert_allclose(mine, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())


def test_correlated_readings_on_a_straight_level_line_match_the_crlb() -> None:
    """On a straight level line the path length is the horizontal distance, so the AR(1) chain is exactly the
    crlb's dense exp(-h / D) shadowing: J' C^-1 J agree."""
    x = np.linspace(-400.0, 600.0, 30)
    path = np.column_stack((x, np.full(30, 250.0), np.full(30, 90.0)))
    sol = Solution(0.0, 0.0, -40.0, 2.1, 4.0, corr_m=75.0)
    mine = reading_information(path[None], sol)[0]
    ref = fisher_information(path[:, 0], path[:, 1], path[:, 2], (0.0, 0.0), sol.n, sol.d0_m,
                             ReadingErrors(sol.sigma_db, 75.0, 0.0), fit_n=True)
    np.testing.assert_allclose(mine, ref, rtol=1e-8, atol=1e-11 * np.abs(ref).max())


def test_correlated_readings_on_a_bent_3d_path_are_dense_gls() -> None:
    """The AR(1) whitening == J' R^-1 J with R = exp(-|s_i - s_j| / D), s the 3-D path length (climbs, turns)."""
    rng = np.random.default_rng(9)
    path = random_paths(rng, 1, 18)[0]
    path[:, 2] += np.linspace(0.0, 80.0, 18)  # climbing
    sol = Solution(-20.0, 30.0, -40.0, 2.5, 3.0, corr_m=45.0)
    mine = reading_information(path[None], sol)[0]
    s = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))))
    r = sol.sigma_db**2 * np.exp(-np.abs(s[:, None] - s[None, :]) / sol.corr_m)
    dx, dy = path[:, 0] - sol.x_m, path[:, 1] - sol.y_m
    d2 = dx * dx + dy * dy + path[:, 2] ** 2
    k = 10.0 * sol.n / LN10 / d2
    jac = np.column_stack((k * dx, k * dy, np.ones(18), -10.0 * np.log10(np.sqrt(d2) / sol.d0_m)))
    ref = jac.T @ np.linalg.solve(r, jac)
    np.testing.assert_allclose(mine, ref, rtol=1e-8, atol=1e-11 * np.abs(ref).max())


def test_inflation_divides_the_new_information_and_a_tight_tilt_prior_is_no_pattern() -> None:
    rng = np.random.default_rng(4)
    paths = random_paths(rng, 5, 10)
    sol = Solution(0.0, 0.0, -40.0, 2.0, 4.0, corr_m=30.0, tilt=0.5)
    np.testing.assert_allclose(reading_information(paths, sol, inflation=3.2), reading_information(paths, sol) / 3.2,
                               rtol=1e-12)
    cov = np.diag([400.0, 300.0])
    four = expected_information(paths, sol, prior_information(cov, 3.0, 0.3))
    five = expected_information(paths, sol, prior_information(cov, 3.0, 0.3, tilt_sd=1e-7))
    np.testing.assert_allclose(five.cov_xy, four.cov_xy, rtol=1e-6)
    loose = expected_information(paths, sol, prior_information(cov, 3.0, 0.3, tilt_sd=1.0))
    assert np.all(loose.det_cov_m4 >= four.det_cov_m4 * (1.0 - 1e-9))  # one more unknown: never more information


def test_circle_radius_is_mls_radius_for_and_exact_for_elongated_ellipses() -> None:
    rng = np.random.default_rng(0)
    lam = np.exp(rng.uniform(0.0, 8.0, (200, 2)))
    lam[:, 1] = lam[:, 0] * np.exp(rng.uniform(-4.6, 0.0, 200))  # axis ratios up to 10
    ang = rng.uniform(0.0, np.pi, 200)
    rot = np.stack((np.stack((np.cos(ang), -np.sin(ang)), -1), np.stack((np.sin(ang), np.cos(ang)), -1)), -2)
    covs = rot @ (lam[:, :, None] * np.eye(2)) @ np.swapaxes(rot, -1, -2)
    mine = circle_radius(covs)
    np.testing.assert_allclose(mine, [radius_for(c) for c in covs], rtol=2e-6)
    # an axis ratio of 1,000: against a 100,000-point quadrature of the same (elliptic-angle) integral
    phi = (np.arange(100_000) + 0.5) * (0.5 * np.pi / 100_000)
    for ratio in (1e2, 1e4, 1e6):
        d = np.cos(phi) ** 2 + np.sin(phi) ** 2 / ratio
        exact = brentq(lambda r, d=d: 1.0 - np.mean(np.exp(-r * r / (2.0 * d))) - 0.95, 1e-6, 3.0, xtol=1e-14)
        np.testing.assert_allclose(circle_radius(np.diag([1.0, 1.0 / ratio])), exact, rtol=1e-9)
    assert abs(float(circle_radius(np.diag([1.0, 1e-14]))) - 1.959964) < 1e-5  # a line: |N(0, 1)|'s 95% point


def test_the_prior_alone_reproduces_mls_reported_radius() -> None:
    """From an ml fit: prior_information(cov_xy) with no readings gives back radius95_m as the estimator reported it,
    and the whole covariance's information (inv of cov[:4, :4]) has the same position marginal."""
    x, y = lawnmower_xy(600, 1200.0)
    x, y = x + 90.0, y - 40.0
    dz = np.full(600, 100.0)
    r = distance_to_rssi(np.sqrt(x * x + y * y + dz * dz), -40.0, 100.0, 2.0)
    r = r + np.random.default_rng(1).normal(0.0, 3.0, 600)
    s = ml_estimate(Readings(x, y, dz, r), weak_prior())
    assert not s.ambiguous
    sol = Solution(s.x, s.y, s.p0_dbm, s.n, s.sigma_db, s.d0_m)
    none = np.empty((1, 0, 3))
    out = expected_information(none, sol, prior_information(s.cov_xy, 3.0, 0.3))
    np.testing.assert_allclose(out.prior_radius95_m, s.radius95_m, rtol=1e-5)
    np.testing.assert_allclose(out.radius95_m[0], s.radius95_m, rtol=1e-5)
    whole = expected_information(none, sol, np.linalg.inv(s.cov[:4, :4]))
    np.testing.assert_allclose(whole.cov_xy[0], s.cov_xy, rtol=1e-6)


def test_shapes_are_checked() -> None:
    sol = Solution(0.0, 0.0, -40.0, 2.0, 4.0)
    pinfo = prior_information(np.eye(2) * 100.0, 3.0, 0.3)
    with pytest.raises(ValueError, match="candidates"):
        expected_information(np.zeros((5, 3)), sol, pinfo)
    with pytest.raises(ValueError, match="prior_info"):
        expected_information(np.zeros((1, 5, 3)), sol, np.eye(3))

"""Expected information of candidate measurement paths: what the next readings would tell ml about the position.

Entry: `expected_information(candidates, sol, prior_info)` -> `ExpectedInformation`; lengths in m, RSSI in dB.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
LN10 = float(np.log(10.0))
MIN_RANGE_M = 1.0  # ml's floor on the slant range (problem.MIN_RANGE_M): the far-field model is meaningless closer
COS2_MIN = 0.03  # ml's cos^2 el floor of the elevation pattern (problem.COS2_MIN)
P95 = 0.95
# quarter-period midpoint rule for the circle probability: the integrand depends on cos^2 theta only, so 64 points
# on [0, pi/2) are ml's 256-point full-period rule (uncertainty.circle_probability) shifted by half a step
_THETA = (np.arange(64) + 0.5) * (0.5 * np.pi / 64)
_COS2 = np.cos(_THETA) ** 2
_SIN2 = 1.0 - _COS2


@dataclass(frozen=True)
class Solution:
    """The current solution the information is linearised at: transmitter x_m, y_m (local east/north m), p0_dbm
    (dBm at d0_m m), n, sigma_db (the shadowing std of one reading, dB: ml's sigma_db), corr_m (the shadowing's
    correlation distance along a path, m; 0: independent readings), tilt (the elevation pattern's coefficient,
    used when the prior information is 5x5)."""

    x_m: float
    y_m: float
    p0_dbm: float
    n: float
    sigma_db: float
    d0_m: float = 100.0
    corr_m: float = 0.0
    tilt: float = 0.0


@dataclass(frozen=True)
class ExpectedInformation:
    """Per candidate c of C: info_xy (C, 2, 2) m^-2, the position's posterior Fisher information (P0, n marginalised);
    cov_xy (C, 2, 2) m^2 its inverse, the expected posterior covariance; det_cov_m4 (C,) its determinant, m^4;
    logdet_gain (C,) nats, ln det prior cov_xy - ln det cov_xy (>= 0: twice the ln of the ellipse's area ratio);
    radius95_m (C,), the circle about the solution holding 95% of N(0, cov_xy), as ml reports radius95_m. prior_cov_xy
    (2, 2) m^2 and prior_radius95_m: the same for no new readings."""

    info_xy: Array
    cov_xy: Array
    det_cov_m4: Array
    logdet_gain: Array
    radius95_m: Array
    prior_cov_xy: Array
    prior_radius95_m: float


def prior_information(cov_xy: npt.ArrayLike, p0_sd_db: float, n_sd: float, tilt_sd: float | None = None) -> Array:
    """Block-diagonal prior information (4, 4) of (x, y, P0, n), or (5, 5) with tilt when tilt_sd is given, from the
    position's covariance cov_xy (2, 2) m^2 (an Estimate's cov_ee/en/nn_m2) and the sds of P0 (dB) and n (-), e.g.
    a calibration's standard errors. Its position marginal is exactly inv(cov_xy); the position-P0/n correlation
    the Estimate does not carry is taken as 0. With the whole ml covariance at hand (MLSolution.cov, 5x5), pass
    inv(cov[:4, :4]) (or inv(cov)) to expected_information instead."""
    c = np.asarray(cov_xy, dtype=float).reshape(2, 2)
    sds = [p0_sd_db, n_sd] + ([] if tilt_sd is None else [tilt_sd])
    info = np.zeros((2 + len(sds), 2 + len(sds)))
    info[:2, :2] = np.linalg.inv(0.5 * (c + c.T))
    info[2:, 2:] = np.diag(1.0 / np.square(np.asarray(sds, dtype=float)))
    return info


def reading_jacobian(candidates: npt.ArrayLike, sol: Solution, pattern: bool = False,
                     pattern_locates: bool = False) -> Array:
    """d mean rssi / d theta (C, K, p) dB per unit of theta at the solution, p = 4 (x_t, y_t, P0, n) or 5 (+ tilt) when
    `pattern`; candidates (C, K, 3): x, y local east/north m, dz the receiver's height above the transmitter m
    (ml's dz_m). A non-finite reading (padding of a shorter path) gives a zero row. `pattern_locates` keeps the
    elevation term's position derivative, which ml's covariance leaves out (covariance.sandwich_cov): off by
    default, so the prediction is on the estimator's scale."""
    cand = np.asarray(candidates, dtype=float)
    ok = np.all(np.isfinite(cand), axis=-1)
    cand = np.where(ok[..., None], cand, 0.0)
    dx, dy, dz = cand[..., 0] - sol.x_m, cand[..., 1] - sol.y_m, cand[..., 2]  # receiver minus transmitter
    h2 = dx * dx + dy * dy
    d2 = np.maximum(h2 + dz * dz, MIN_RANGE_M**2)
    k = 10.0 * sol.n / LN10 / d2  # d mean / d x_t = k * (x_r - x_t)
    g = -5.0 * np.log10(d2 / sol.d0_m**2)  # -10 log10(d / d0): d mean / d n
    cols = [k * dx, k * dy, np.ones_like(d2), g]
    if pattern:
        c2 = h2 / d2
        live = c2 > COS2_MIN
        if pattern_locates:  # d q / d x_t = 20/ln10 (1/d2 - 1/h2) dx, zero on the floor (problem.predict)
            kq = np.where(live, sol.tilt * 20.0 / LN10 * (1.0 / d2 - 1.0 / np.maximum(h2, 1e-9)), 0.0)
            cols[0], cols[1] = cols[0] + kq * dx, cols[1] + kq * dy
        cols.append(10.0 * np.log10(np.maximum(c2, COS2_MIN)))
    return np.asarray(np.stack(cols, axis=-1) * ok[..., None], dtype=float)


def whiten(jac: Array, candidates: npt.ArrayLike, corr_m: float) -> Array:
    """The Jacobian (C, K, p) whitened along each path for shadowing correlated as exp(-s / corr_m), s the 3-D path
    length (m): row k becomes (j_k - phi_k j_{k-1}) / sqrt(1 - phi_k^2), phi_k = exp(-step_k / corr_m), so that
    sum_k w_k w_k' = J' R^-1 J exactly (R the exponential correlation: a Markov chain along a path). corr_m <= 0:
    independent readings, J unchanged. A reading after a non-finite one starts a new chain."""
    cand = np.asarray(candidates, dtype=float)
    if corr_m <= 0.0 or cand.shape[1] < 2:
        return jac
    ok = np.all(np.isfinite(cand), axis=-1)
    step = np.sqrt(np.sum(np.diff(cand, axis=1) ** 2, axis=-1))  # (C, K - 1) m
    link = ok[:, 1:] & ok[:, :-1]
    step = np.where(link, step, np.inf)
    phi = np.exp(-step / corr_m)
    # 1 - phi^2 by expm1: exact for short steps; a repeat of the same position (step 0) adds nothing
    one_m = -np.expm1(-2.0 * step / corr_m)
    c = np.where(one_m > 0.0, 1.0 / np.sqrt(np.maximum(one_m, 1e-300)), 0.0)
    out = jac.copy()
    out[:, 1:] = (jac[:, 1:] - phi[..., None] * jac[:, :-1]) * c[..., None]
    return out


def circle_radius(cov_xy: npt.ArrayLike, p: float = P95) -> Array:
    """Radius (m) of the circle about the solution holding probability p of N(0, cov), for a batch cov (..., 2, 2)
    m^2: ml's uncertainty.radius_for, vectorised. With tan theta = eps tan phi (eps^2 = lam_lo / lam_hi, the
    ellipse's own angle) the circle probability is P(r) = 1 - mean_phi exp(-r^2 / (2 lam_hi D)),
    D = cos^2 phi + eps^2 sin^2 phi: smooth however elongated the ellipse, so 64 quarter-period points stay exact to
    ~1e-12 (radius_for's 256 angles in theta do not: 1% low at an axis ratio of 50, 18% at 100). Solved by a Newton
    iteration bracketed by the circles of the two eigenvalues alone (Anderson's inequality)."""
    cov = np.asarray(cov_xy, dtype=float)
    shape = cov.shape[:-2]
    cov = cov.reshape(-1, 2, 2)
    a, b, d = cov[:, 0, 0], 0.5 * (cov[:, 0, 1] + cov[:, 1, 0]), cov[:, 1, 1]
    half, disc = 0.5 * (a + d), np.sqrt(0.25 * (a - d) ** 2 + b * b)
    lam_hi, lam_lo = np.maximum(half + disc, 1e-12), np.maximum(half - disc, 1e-12)
    q = -2.0 * np.log(1.0 - p)
    lo, hi = np.sqrt(q * lam_lo), np.sqrt(q * lam_hi)
    inv_ld = 1.0 / (lam_hi[:, None] * (_COS2[None, :] + (lam_lo / lam_hi)[:, None] * _SIN2[None, :]))  # (B, 64)
    r = hi.copy()
    for _ in range(60):
        ex = np.exp(-0.5 * (r * r)[:, None] * inv_ld)
        f = 1.0 - np.mean(ex, axis=1) - p
        df = np.mean(ex * inv_ld, axis=1) * r
        lo, hi = np.where(f < 0.0, r, lo), np.where(f >= 0.0, r, hi)
        nr = r - f / np.maximum(df, 1e-300)
        nr = np.where((nr > lo) & (nr < hi), nr, 0.5 * (lo + hi))  # Newton outside the bracket: bisect
        done = np.abs(nr - r) <= 1e-12 * hi
        r = nr
        if np.all(done):
            break
    return np.asarray(r.reshape(shape), dtype=float)


def _inv_2x2(m: Array) -> tuple[Array, Array]:
    """Inverse and determinant of a batch (..., 2, 2) of symmetric matrices."""
    det = m[..., 0, 0] * m[..., 1, 1] - m[..., 0, 1] * m[..., 1, 0]
    inv = np.empty_like(m)
    inv[..., 0, 0], inv[..., 1, 1] = m[..., 1, 1] / det, m[..., 0, 0] / det
    inv[..., 0, 1] = inv[..., 1, 0] = -0.5 * (m[..., 0, 1] + m[..., 1, 0]) / det
    return inv, det


def reading_information(candidates: npt.ArrayLike, sol: Solution, pattern: bool = False, inflation: float = 1.0,
                        pattern_locates: bool = False) -> Array:
    """The Fisher information (C, p, p) of theta that each candidate's K readings add, in units of theta^-2
    (m^-2 for the position block): sum_k w_k w_k' / (sigma_db^2 inflation), w the whitened Jacobian rows."""
    cand = np.asarray(candidates, dtype=float)
    if cand.ndim != 3 or cand.shape[-1] != 3:
        raise ValueError(f"candidates must be (C, K, 3), got {cand.shape}")
    w = whiten(reading_jacobian(cand, sol, pattern, pattern_locates), cand, sol.corr_m)
    return np.asarray(np.matmul(w.transpose(0, 2, 1), w) / (sol.sigma_db**2 * inflation), dtype=float)


def expected_information(candidates: npt.ArrayLike, sol: Solution, prior_info: npt.ArrayLike, inflation: float = 1.0,
                         pattern_locates: bool = False) -> ExpectedInformation:
    """The expected posterior of the position after each candidate path's readings.

    candidates (C, K, 3): K readings (x, y local east/north m, dz height above the transmitter m) for each of C
    paths, NaN rows as padding of shorter ones; sol: the current solution; prior_info (p, p): the information of
    theta = (x, y, P0, n) (p = 4) or (x, y, P0, n, tilt) (p = 5, adds the elevation pattern term) from the samples
    so far, units theta^-2 (prior_information builds it from an Estimate's 2x2 covariance); inflation: the variance
    factor on the new readings; pass ml's COVERAGE_INFLATION with a prior taken from ml's reported (inflated)
    covariance, so that cov_xy and radius95_m are on the scale the estimator reports. pattern_locates: see
    reading_jacobian. Cost: O(C K p^2), one batched p x p inverse per candidate."""
    pinfo = np.asarray(prior_info, dtype=float)
    p = pinfo.shape[0]
    if pinfo.shape != (p, p) or p not in (4, 5):
        raise ValueError(f"prior_info must be (4, 4) or (5, 5), got {pinfo.shape}")
    f_new = reading_information(candidates, sol, p == 5, inflation, pattern_locates)
    post = f_new + 0.5 * (pinfo + pinfo.T)
    cov_full = np.linalg.inv(post)  # (C, p, p): batched; its (x, y) block is the Schur complement's inverse
    cov_xy = 0.5 * (cov_full[:, :2, :2] + cov_full[:, :2, :2].transpose(0, 2, 1))
    info_xy, det_cov = _inv_2x2(cov_xy)
    prior_cov = np.linalg.inv(0.5 * (pinfo + pinfo.T))[:2, :2]
    prior_cov = 0.5 * (prior_cov + prior_cov.T)
    prior_det = float(prior_cov[0, 0] * prior_cov[1, 1] - prior_cov[0, 1] ** 2)
    radii = circle_radius(np.concatenate((cov_xy, prior_cov[None]), axis=0))
    return ExpectedInformation(info_xy, cov_xy, det_cov, np.log(prior_det) - np.log(det_cov), radii[:-1],
                               prior_cov, float(radii[-1]))

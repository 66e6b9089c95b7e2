"""The Cramér-Rao lower bound of a survey: how well ANY unbiased estimator can place the transmitter.

Model: rssi_i = P0 - 10 n log10(d_i / d0) + s_i + w_i, with s a Gaussian shadowing field of std sigma_s and
correlation exp(-h_ij / D) over the HORIZONTAL distance h_ij between samples (the simulator's field is a function of
ground position), and w independent per reading (fast fading after the sensor's window maximum, quantisation).
Unknowns (x, y, P0) and optionally n. Fisher information F = J' C^-1 J with J = d mean / d theta at the truth and
C = sigma_s^2 R + sigma_w^2 I (N, N): O(N^2) memory and O(N^3) time, so this is a benchmark tool (a 4500-sample
flight takes a few seconds), never a hot path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.linalg import cho_factor, cho_solve
from scipy.spatial.distance import pdist, squareform

from rssiloc.services.estimator.ml.uncertainty import radius_for

Array = npt.NDArray[np.float64]
LN10 = float(np.log(10.0))


def fading_max_std_db(k_factor: float, reads: int = 10, n_draws: int = 20000, seed: int = 0) -> float:
    """Std (dB) of the maximum of `reads` independent Rician power reads with K-factor `k_factor` (linear), by a
    seeded Monte Carlo: the white part of the reported RSSI's error."""
    rng = np.random.default_rng(seed)
    nu = np.sqrt(k_factor / (k_factor + 1.0))
    s = np.sqrt(1.0 / (2.0 * (k_factor + 1.0)))
    re = nu + s * rng.standard_normal((n_draws, reads))
    im = s * rng.standard_normal((n_draws, reads))
    p_db = 10.0 * np.log10(np.max(re * re + im * im, axis=1))
    return float(np.std(p_db))


@dataclass(frozen=True)
class ReadingErrors:
    """A reading's error: shadowing of std sigma_s_db (dB) correlated as exp(-h / corr_m) over horizontal distance
    h (m), plus white noise of std sigma_w_db (dB)."""

    sigma_s_db: float
    corr_m: float
    sigma_w_db: float


def fisher_information(x_m: Array, y_m: Array, dz_m: Array, tx_m: tuple[float, float], n: float, d0_m: float,
                       errors: ReadingErrors, fit_n: bool = False) -> Array:
    """F (p, p), p = 3 (x, y, P0) or 4 (+ n). Samples x, y, dz (N,) m; truth tx_m (x, y) m; path-loss exponent n
    at reference distance d0_m m."""
    dx, dy = tx_m[0] - x_m, tx_m[1] - y_m
    d2 = dx * dx + dy * dy + dz_m * dz_m
    k = -10.0 * n / LN10 / d2  # d mean / d tx_x = k * dx
    cols = [k * dx, k * dy, np.ones_like(d2)]
    if fit_n:
        cols.append(-5.0 * np.log10(d2 / d0_m**2))
    jac = np.column_stack(cols)
    h = squareform(pdist(np.column_stack((x_m, y_m))))
    cov = errors.sigma_s_db**2 * np.exp(-h / max(errors.corr_m, 1e-9))
    cov[np.diag_indices_from(cov)] += errors.sigma_w_db**2
    del h
    cf = cho_factor(cov, lower=True, overwrite_a=True, check_finite=False)
    return np.asarray(jac.T @ cho_solve(cf, jac, check_finite=False), dtype=float)


def position_bound(fim: Array) -> Array:
    """The (2, 2) position block of F^-1, m^2: the covariance floor of an unbiased (x, y) estimate."""
    inv = np.linalg.inv(fim)
    return np.asarray(0.5 * (inv[:2, :2] + inv[:2, :2].T), dtype=float)


def bound_median_error_m(cov_xy: Array) -> float:
    """The median radial error (m) an efficient estimator would have: the 50% circle of the bound."""
    return radius_for(cov_xy, 0.5)


def bound_rms_error_m(cov_xy: Array) -> float:
    return float(np.sqrt(np.trace(cov_xy)))

"""Fit the path-loss parameters (P0 at d0, n) from readings of a transmitter at known ranges (the first loiter)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rssiloc.services.runtime.model_constants import D0_M

Array = npt.NDArray[np.float64]

MIN_LOG10_SPREAD = 0.03  # std of log10(d): below this (ranges within ~±7%) n and P0 are not separable
MAX_N_SE = 0.3  # a fitted n less certain than this is worse than a sensible prior (2 +- 0.3 covers open terrain)


@dataclass(frozen=True)
class PathLossFit:
    """P0 dBm at d0_m, exponent n, shadowing sigma dB, standard errors (dB, -), samples used, n from the prior?"""

    p0_dbm: float
    d0_m: float
    n: float
    sigma_db: float
    p0_se_db: float
    n_se: float | None
    n_samples: int
    n_from_prior: bool


def fit_pathloss(d_m: npt.ArrayLike, rssi_dbm: npt.ArrayLike, d0_m: float = D0_M, n_prior: float = 2.0,
                 min_log10_spread: float = MIN_LOG10_SPREAD, max_n_se: float = MAX_N_SE) -> PathLossFit:
    """Least squares of rssi = P0 - 10 n log10(d / d0) over slant ranges d (N,) m and readings rssi (N,) dBm.

    When the ranges' spread (std of log10 d) is below `min_log10_spread`, n cannot be told from P0: n = n_prior and
    only P0 is fitted (`n_from_prior`, n_se None); likewise when the fitted n's standard error exceeds `max_n_se`.
    Standard errors from the residual variance (OLS; spatially correlated shadowing makes them optimistic).
    Needs N >= 3.
    """
    d = np.asarray(d_m, dtype=float)
    r = np.asarray(rssi_dbm, dtype=float)
    ok = np.isfinite(d) & np.isfinite(r) & (d > 0)
    d, r = d[ok], r[ok]
    m = d.size
    if m < 3:
        raise ValueError(f"need at least 3 readings to fit the path loss, got {m}")
    g = -10.0 * np.log10(d / d0_m)  # rssi = P0 + n g
    if float(np.std(np.log10(d))) >= min_log10_spread:
        a = np.column_stack((np.ones(m), g))
        coef, *_ = np.linalg.lstsq(a, r, rcond=None)
        res = r - a @ coef
        s2 = float(np.sum(res**2) / max(m - 2, 1))
        cov = s2 * np.linalg.inv(a.T @ a)
        if float(np.sqrt(cov[1, 1])) <= max_n_se:
            return PathLossFit(float(coef[0]), d0_m, float(coef[1]), float(np.sqrt(s2)), float(np.sqrt(cov[0, 0])),
                               float(np.sqrt(cov[1, 1])), m, False)
    p0 = float(np.mean(r - n_prior * g))
    res = r - (p0 + n_prior * g)
    sigma = float(np.sqrt(np.sum(res**2) / max(m - 1, 1)))
    return PathLossFit(p0, d0_m, float(n_prior), sigma, sigma / np.sqrt(m), None, m, True)

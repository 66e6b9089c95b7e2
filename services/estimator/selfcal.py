"""Calibrate from the survey itself when nothing else is known: fit position, P0 and n jointly.

rssi_i = P0 - 10 n log10(d_i / d0), d_i the slant range from sample i to an unknown (x, y) at a known height: four
unknowns, identifiable when the flight covers a range of distances. Robust (soft-L1) non-linear least squares from
scipy, started at the strongest reading's position. Source "self" in the Calibration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from rssiloc.services.estimator.calibration import D0_M

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SelfCalibration:
    p0_dbm: float
    d0_m: float
    n: float
    sigma_db: float
    x: float
    y: float
    n_samples: int


def self_calibrate(x_m: Array, y_m: Array, dz_m: Array, rssi_dbm: Array, n_prior: float = 2.0,
                   d0_m: float = D0_M) -> SelfCalibration:
    """x, y (N,) local metres; dz (N,) receiver height above the transmitter, m; rssi (N,) dBm. n bounded to
    [1, 6] (free space to heavy clutter), P0 to [-150, 20] dBm."""
    if x_m.size < 5:
        raise ValueError("need at least 5 samples to self-calibrate")
    i0 = int(np.argmax(rssi_dbm))
    d_start = np.sqrt((x_m - x_m[i0]) ** 2 + (y_m - y_m[i0]) ** 2 + dz_m**2)
    p0_start = float(np.median(rssi_dbm + 10 * n_prior * np.log10(np.maximum(d_start, 1.0) / d0_m)))

    def residual(th: Array) -> Array:
        d = np.sqrt((x_m - th[0]) ** 2 + (y_m - th[1]) ** 2 + dz_m**2)
        return np.asarray(th[2] - 10 * th[3] * np.log10(np.maximum(d, 1.0) / d0_m) - rssi_dbm)

    start = np.array([x_m[i0], y_m[i0], np.clip(p0_start, -149.0, 19.0), n_prior])
    fit = least_squares(residual, start, loss="soft_l1", f_scale=3.0,
                        bounds=([-np.inf, -np.inf, -150.0, 1.0], [np.inf, np.inf, 20.0, 6.0]))
    res = residual(fit.x)
    sigma = float(np.sqrt(np.mean(res**2)))
    return SelfCalibration(float(fit.x[2]), d0_m, float(fit.x[3]), sigma, float(fit.x[0]), float(fit.x[1]),
                           int(x_m.size))

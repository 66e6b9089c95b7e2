"""The paper's baseline ("SVD" in its Table I): linear multilateration over ALL samples."""

from __future__ import annotations

import numpy.typing as npt

from rssiloc.services.estimator.multilateration import LinearSolution, solve
from rssiloc.services.estimator.pathloss import horizontal_range_sq, rssi_to_distance


def svd_estimate(x_m: npt.ArrayLike, y_m: npt.ArrayLike, dz_m: npt.ArrayLike, rssi_dbm: npt.ArrayLike,
                 p0_dbm: float, d0_m: float, n: float) -> LinearSolution:
    """Every sample is a node. x, y (N,) local metres; dz (N,) receiver height above the transmitter, m;
    rssi (N,) dBm; P0 dBm at d0 m; path-loss exponent n. Needs N >= 3."""
    d = rssi_to_distance(rssi_dbm, p0_dbm, d0_m, n)
    return solve(x_m, y_m, horizontal_range_sq(d, dz_m))

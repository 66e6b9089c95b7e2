"""The log-distance path-loss model and the slant-range geometry of an airborne receiver.

P_r(d) = P0 - 10 n log10(d / d0) + X,  X ~ N(0, sigma)   (the seed's eq. 2, P0 measured at d0)
The UAV flies 40-300 m above the transmitter, so the range from RSSI is a SLANT range; the multilateration works in
the horizontal plane with r_h^2 = d^2 - dz^2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PathLoss:
    """The model's constants, as a calibration gives them: P0 (dBm) at d0_m (m) and the exponent n."""

    p0_dbm: float
    d0_m: float
    n: float


def rssi_to_distance(rssi_dbm: npt.ArrayLike, p0_dbm: float, d0_m: float, n: float) -> Array:
    """Slant distance in metres from RSSI in dBm: d = d0 * 10^((P0 - P_r) / (10 n)). Shape follows `rssi_dbm`."""
    return np.asarray(d0_m * np.power(10.0, (p0_dbm - np.asarray(rssi_dbm, dtype=float)) / (10.0 * n)), dtype=float)


def distance_to_rssi(d_m: npt.ArrayLike, p0_dbm: float, d0_m: float, n: float) -> Array:
    """Mean received power in dBm at slant distance `d_m` (the inverse of `rssi_to_distance`)."""
    return np.asarray(p0_dbm - 10.0 * n * np.log10(np.asarray(d_m, dtype=float) / d0_m), dtype=float)


def horizontal_range_sq(d_m: npt.ArrayLike, dz_m: npt.ArrayLike) -> Array:
    """Squared horizontal range, m^2: d^2 - dz^2, NOT clipped at 0.

    Why unclipped: the linear multilateration is linear in r^2, and a short noisy d (d < dz) is information that the
    receiver is nearly overhead; clipping at 0 would bias those rows, a negative r^2 keeps the least-squares unbiased
    in d^2. `dz_m` is the receiver height above the transmitter (UAV height above home - transmitter height).
    """
    d = np.asarray(d_m, dtype=float)
    dz = np.asarray(dz_m, dtype=float)
    return np.asarray(d * d - dz * dz, dtype=float)

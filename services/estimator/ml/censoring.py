"""Readings at the sensor's limits carry only a bound: at the ceiling the true power is >= it, at the floor <= it.

A receiver that saturates reports its ceiling many times (the AERPAW runs: 6-10% of the readings sit at exactly
their maximum); fitting those as exact values biases the range short near the transmitter. The likelihood of a
censored reading penalises only a prediction on the wrong side of the limit (a one-sided residual, the hinge
approximation of the Tobit term).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
LIMIT_TOL_DB = 0.01  # readings within this of the extreme are the same (quantised) limit value
MIN_AT_LIMIT_FRAC = 0.01  # an extreme value this frequent is a saturation, not one strong reading
MIN_AT_LIMIT = 3


@dataclass(frozen=True)
class Limits:
    """Detected limits in dB (None when the readings show none): ceiling (right-censored), floor (left)."""

    ceiling_dbm: float | None
    floor_dbm: float | None


def detect_limits(rssi_dbm: Array, ceiling_dbm: float | None = None, floor_dbm: float | None = None) -> Limits:
    """A limit is a known one (argument) or an extreme value repeated in at least 1% of the (N,) readings."""
    if rssi_dbm.size == 0:
        return Limits(ceiling_dbm, floor_dbm)
    need = max(MIN_AT_LIMIT, int(np.ceil(MIN_AT_LIMIT_FRAC * rssi_dbm.size)))
    hi, lo = float(np.max(rssi_dbm)), float(np.min(rssi_dbm))
    if ceiling_dbm is None and int(np.sum(rssi_dbm >= hi - LIMIT_TOL_DB)) >= need:
        ceiling_dbm = hi
    if floor_dbm is None and int(np.sum(rssi_dbm <= lo + LIMIT_TOL_DB)) >= need:
        floor_dbm = lo
    return Limits(ceiling_dbm, floor_dbm)


def censored_flags(rssi_dbm: Array, limits: Limits) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """(N,) bool pairs: at the ceiling, at the floor."""
    at_hi = (np.zeros(rssi_dbm.size, dtype=bool) if limits.ceiling_dbm is None
             else rssi_dbm >= limits.ceiling_dbm - LIMIT_TOL_DB)
    at_lo = (np.zeros(rssi_dbm.size, dtype=bool) if limits.floor_dbm is None
             else rssi_dbm <= limits.floor_dbm + LIMIT_TOL_DB)
    return at_hi, at_lo & ~at_hi

"""What ml is given for one channel: the readings in time order, where each was taken, and what the sensor says of
them (its limits, its sample interval)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Readings:
    """x_m, y_m (N,) local m; dz_m (N,) receiver height above the transmitter, m; rssi_dbm (N,) dB(m), in time
    order. attitude_rad (N, 3) roll, pitch, yaw of the aircraft at each reading (NaN rows where unknown) or None;
    ceiling_dbm / floor_dbm: the sensor's known limits (None: detected from the readings); sample_interval_s: the
    median interval between readings, s (None: unknown)."""

    x_m: Array
    y_m: Array
    dz_m: Array
    rssi_dbm: Array
    attitude_rad: Array | None = None
    ceiling_dbm: float | None = None
    floor_dbm: float | None = None
    sample_interval_s: float | None = None

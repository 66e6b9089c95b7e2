"""Synthetic flights for tests and benchmarks (the real simulator lives in services/simulator; this is a closed form).

A UAV flies a lawnmower over a square survey centred near the transmitter at a fixed height; RSSI follows the
log-distance model exactly (sigma_db=0) or with Gaussian shadowing, seeded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rssiloc.schemas.messages import RssiSample
from rssiloc.services.estimator.pathloss import distance_to_rssi
from rssiloc.services.runtime.geo.frame import LocalFrame

Array = npt.NDArray[np.float64]
T0_NS = 1_714_554_000_000_000_000  # 2024-05-01T09:00:00Z


@dataclass(frozen=True)
class Flight:
    """Arrays (N,): t_ns, lat, lon, rel_alt_m, rssi_dbm; the transmitter's lat/lon; x, y local metres."""

    t_ns: npt.NDArray[np.int64]
    lat: Array
    lon: Array
    rel_alt_m: Array
    rssi_dbm: Array
    tx_lat: float
    tx_lon: float

    def samples(self, vehicle: str = "1", channel: int = 0, attitude: bool = False) -> list[RssiSample]:
        """One RssiSample per point; `attitude`: level flight (roll = pitch = 0) along the track's heading, so the
        estimator takes its attitude-pattern path (the readings carry no pattern)."""
        if not attitude:
            return [RssiSample(int(t), vehicle, channel, float(a), float(o), float(h) + 100.0, float(h), float(r))
                    for t, a, o, h, r in zip(self.t_ns, self.lat, self.lon, self.rel_alt_m, self.rssi_dbm,
                                             strict=True)]
        dn = np.gradient(self.lat)
        de = np.gradient(self.lon) * np.cos(np.radians(self.lat))
        yaw = np.degrees(np.arctan2(de, dn))
        return [RssiSample(int(t), vehicle, channel, float(a), float(o), float(h) + 100.0, float(h), float(r), 0.0,
                           0.0, float(w))
                for t, a, o, h, r, w in zip(self.t_ns, self.lat, self.lon, self.rel_alt_m, self.rssi_dbm, yaw,
                                            strict=True)]


def lawnmower_xy(n: int, side_m: float = 1500.0, legs: int = 8) -> tuple[Array, Array]:
    """n points along a lawnmower of `legs` legs over a square of side `side_m` centred at 0, metres."""
    s = np.linspace(0.0, 1.0, n, endpoint=False) * legs
    leg = np.floor(s)
    frac = s - leg
    x = (np.where(leg % 2 == 0, frac, 1.0 - frac) - 0.5) * side_m
    y = ((leg + 0.5) / legs - 0.5) * side_m
    return x, y


def circle_xy(n: int, radius_m: float, turns: float = 2.0, cx: float = 0.0, cy: float = 0.0) -> tuple[Array, Array]:
    a = np.linspace(0.0, 2 * np.pi * turns, n, endpoint=False)
    return cx + radius_m * np.cos(a), cy + radius_m * np.sin(a)


def flight(tx_lat: float, tx_lon: float, n: int = 1000, height_m: float = 100.0, p0_dbm: float = -40.0,
           d0_m: float = 100.0, n_exp: float = 2.0, sigma_db: float = 0.0, seed: int = 0, side_m: float = 1500.0,
           offset_m: tuple[float, float] = (120.0, -80.0), xy: tuple[Array, Array] | None = None) -> Flight:
    """A 1 Hz flight around a transmitter at (tx_lat, tx_lon), 0 m above home; the survey centre is offset_m
    (east, north) from it. RSSI = the model at the slant range, plus N(0, sigma_db) when sigma_db > 0."""
    frame = LocalFrame(tx_lat, tx_lon)
    x, y = xy if xy is not None else lawnmower_xy(n, side_m)
    x, y = x + offset_m[0], y + offset_m[1]
    lat, lon = frame.to_geodetic(x, y)
    h = np.full(x.size, height_m)
    d = np.sqrt(x * x + y * y + h * h)
    rssi = distance_to_rssi(d, p0_dbm, d0_m, n_exp)
    if sigma_db > 0:
        rssi = rssi + np.random.default_rng(seed).normal(0.0, sigma_db, x.size)
    t = T0_NS + np.arange(x.size, dtype=np.int64) * 1_000_000_000
    return Flight(t, lat, lon, h, rssi, tx_lat, tx_lon)

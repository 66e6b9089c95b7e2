"""Per-(vehicle, channel) sample storage: growing numpy arrays, projected once into a fixed local frame."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from rssiloc.services.runtime.geo.frame import LocalFrame

Array = npt.NDArray[np.float64]


class Track:
    """The samples of one channel of one vehicle, in arrival order.

    Arrays (all (n,)): t_ns int64 source time; lat, lon degrees; rel_alt_m metres above home; rssi_dbm; x, y metres
    in a transverse Mercator frame centred on the FIRST sample (fixed, so earlier projections never change: a replay
    gives the same numbers; within 50 km of the centre its scale error is below 3e-5); attitude_rad (n, 3) roll,
    pitch, yaw radians, NaN where the sample had none.
    """

    ROWS = 9  # lat, lon, rel_alt, rssi, x, y, roll, pitch, yaw

    INITIAL = 128  # samples; doubled as needed: a new track costs ~10 kB, so a table of them stays small

    def __init__(self) -> None:
        self.n = 0
        self.frame: LocalFrame | None = None
        self.far_run = 0  # samples in a row rejected as far from this track (the engine's restart rule)
        self._t = np.zeros(self.INITIAL, dtype=np.int64)
        self._f = np.zeros((self.ROWS, self.INITIAL), dtype=float)

    def _grow(self) -> None:
        size = self._t.size * 2
        t = np.zeros(size, dtype=np.int64)
        t[: self.n] = self._t[: self.n]
        f = np.zeros((self.ROWS, size), dtype=float)
        f[:, : self.n] = self._f[:, : self.n]
        self._t, self._f = t, f

    def append(self, t_ns: int, lat: float, lon: float, rel_alt_m: float, rssi_dbm: float,
               attitude_rad: tuple[float, float, float] | None = None) -> None:
        if self.frame is None:
            self.frame = LocalFrame(lat, lon)
        if self.n == self._t.size:
            self._grow()
        x, y = self.frame.to_local([lat], [lon])
        i = self.n
        self._t[i] = t_ns
        roll, pitch, yaw = attitude_rad if attitude_rad is not None else (np.nan, np.nan, np.nan)
        self._f[:, i] = (lat, lon, rel_alt_m, rssi_dbm, x[0], y[0], roll, pitch, yaw)
        self.n += 1

    def extend(self, t_ns: npt.ArrayLike, lat: npt.ArrayLike, lon: npt.ArrayLike, rel_alt_m: npt.ArrayLike,
               rssi_dbm: npt.ArrayLike, attitude_rad: npt.ArrayLike | None = None) -> None:
        """Append many samples at once (offline); same result as appending them one by one. attitude_rad (N, 3)
        radians (NaN rows: none) or None."""
        t = np.asarray(t_ns, dtype=np.int64)
        la, lo = np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)
        if t.size == 0:
            return
        if self.frame is None:
            self.frame = LocalFrame(float(la[0]), float(lo[0]))
        while self.n + t.size > self._t.size:
            self._grow()
        x, y = self.frame.to_local(la, lo)
        s = slice(self.n, self.n + t.size)
        self._t[s] = t
        att = (np.full((t.size, 3), np.nan) if attitude_rad is None
               else np.asarray(attitude_rad, dtype=float).reshape(t.size, 3))
        self._f[:, s] = np.vstack((la, lo, np.asarray(rel_alt_m, dtype=float), np.asarray(rssi_dbm, dtype=float), x, y,
                                   att.T))
        self.n += t.size

    @property
    def t_ns(self) -> npt.NDArray[np.int64]:
        return self._t[: self.n]

    @property
    def lat(self) -> Array:
        return self._f[0, : self.n]

    @property
    def lon(self) -> Array:
        return self._f[1, : self.n]

    @property
    def rel_alt_m(self) -> Array:
        return self._f[2, : self.n]

    @property
    def rssi_dbm(self) -> Array:
        return self._f[3, : self.n]

    @property
    def x(self) -> Array:
        return self._f[4, : self.n]

    @property
    def y(self) -> Array:
        return self._f[5, : self.n]

    @property
    def attitude_rad(self) -> Array:
        """(n, 3) roll, pitch, yaw radians; NaN rows where the sample had no attitude."""
        return self._f[6:9, : self.n].T

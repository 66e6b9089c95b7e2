"""Local metric frames and geodesic helpers.

Estimators never solve in degrees: positions go to a transverse Mercator centred on the data (east x, north y,
metres), which is conformal and accurate to well under a metre within tens of km of its centre, at any latitude
(a centre on a pole included: the cylinder is tangent along the meridian through the pole, so the pole is as
ordinary a point as any other) and across the antimeridian (the centre longitude is a circular mean).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from pyproj import Geod, Transformer
from pyproj.enums import TransformDirection

EARTH_RADIUS_M = 6_371_008.8  # IUGG mean radius, for the paper's haversine
GEOD = Geod(ellps="WGS84")

Array = npt.NDArray[np.float64]


def circular_mean_deg(lon_deg: npt.ArrayLike) -> float:
    """Mean longitude in degrees (-180, 180], correct across the antimeridian."""
    rad = np.radians(np.asarray(lon_deg, dtype=float))
    return float(np.degrees(np.arctan2(np.sin(rad).mean(), np.cos(rad).mean())))


class LocalFrame:
    """A transverse Mercator frame centred at (lat0, lon0): to_local(lat, lon) -> (x east m, y north m). lat0 may be
    +-90 (x, y are then metres along and across the meridian lon0 through the pole); NaN or out of range is a
    ValueError."""

    def __init__(self, lat0: float, lon0: float) -> None:
        if not (-90.0 <= lat0 <= 90.0 and -180.0 <= lon0 <= 180.0):
            raise ValueError(f"frame centre out of range: {lat0}, {lon0}")
        self.lat0 = float(lat0)
        self.lon0 = float(lon0)
        # one explicit pipeline (degrees -> tmerc on WGS84), both directions: the same numbers as a CRS-to-CRS
        # transformer to 1e-13 deg, ~150x cheaper to build (no operation search), which a track per new id needs
        self._tm = Transformer.from_pipeline(
            "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
            f"+step +proj=tmerc +lat_0={self.lat0:.10f} +lon_0={self.lon0:.10f} +k=1 +x_0=0 +y_0=0 +ellps=WGS84")

    @classmethod
    def centred_on(cls, lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike) -> LocalFrame:
        lat = np.asarray(lat_deg, dtype=float)
        if lat.size == 0:
            raise ValueError("cannot centre a frame on no points")
        return cls(float(lat.mean()), circular_mean_deg(lon_deg))

    def to_local(self, lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike) -> tuple[Array, Array]:
        """(N,) degrees -> (N,) x east, (N,) y north, metres."""
        x, y = self._tm.transform(np.asarray(lon_deg, dtype=float), np.asarray(lat_deg, dtype=float))
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float)

    def to_geodetic(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> tuple[Array, Array]:
        """(N,) metres -> (N,) lat, (N,) lon degrees, lon wrapped to [-180, 180]."""
        lon, lat = self._tm.transform(np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float),
                                      direction=TransformDirection.INVERSE)
        lon = (np.asarray(lon, dtype=float) + 180.0) % 360.0 - 180.0
        return np.asarray(lat, dtype=float), lon


def geodesic_distance_m(lat1: npt.ArrayLike, lon1: npt.ArrayLike,
                        lat2: npt.ArrayLike, lon2: npt.ArrayLike) -> Array:
    """WGS84 geodesic distance in metres (vectorised over broadcastable arrays)."""
    a1, o1, a2, o2 = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (lat1, lon1, lat2, lon2)))
    _, _, dist = GEOD.inv(o1, a1, o2, a2)
    return np.asarray(dist, dtype=float)


def haversine_m(lat1: npt.ArrayLike, lon1: npt.ArrayLike, lat2: npt.ArrayLike, lon2: npt.ArrayLike) -> Array:
    """Great-circle distance on a sphere of EARTH_RADIUS_M: the paper's H(p_i, p_j) (its error metric too)."""
    p1, l1, p2, l2 = (np.radians(np.asarray(v, dtype=float)) for v in (lat1, lon1, lat2, lon2))
    h = np.sin((p2 - p1) / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin((l2 - l1) / 2) ** 2
    return np.asarray(2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(np.clip(h, 0.0, 1.0))), dtype=float)


def offset_deg(lat_deg: float, lon_deg: float, east_m: npt.ArrayLike, north_m: npt.ArrayLike) -> tuple[Array, Array]:
    """Points at (east, north) metres from (lat, lon) in its own local frame -> (lat, lon) degrees."""
    return LocalFrame(lat_deg, lon_deg).to_geodetic(east_m, north_m)

"""GeoJSON (RFC 7946) geometry for the map: the 95% region of a position covariance, circles, lines, points.

Positions are [lon, lat] in degrees WGS84, rounded to 1e-7 deg (~1 cm: the precision of a MAVLink fix). Offsets in
metres east and north of a centre become positions along the geodesic (pyproj.Geod.fwd, whole arrays at once), so a
region is right at any latitude. Polygons follow the right-hand rule (exterior rings counterclockwise) and close on
their first position; a polygon or line that crosses the antimeridian is cut there into a Multi* geometry (RFC 7946
section 3.1.9), each part within [-180, 180].
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import numpy.typing as npt
from pyproj import Geod

Array = npt.NDArray[np.float64]
GEOD = Geod(ellps="WGS84")
DECIMALS = 7  # 1e-7 deg, ~1 cm
CHI2_2_95 = 5.991464547107979  # chi-square, 2 dof, 95%: the ellipse x' C^-1 x <= this holds 95% of N(0, C)
RING_POINTS = 72  # vertices of an ellipse or circle: 5 deg steps, smooth at any zoom a region is looked at
Position = list[float]
Geometry = dict[str, Any]


def offsets_to_lonlat(lon0: float, lat0: float, east_m: Array, north_m: Array) -> tuple[Array, Array]:
    """Positions (N,) deg at `east_m`, `north_m` (N,) metres from (lon0, lat0), longitudes continuous about lon0 (not
    wrapped: a ring across the antimeridian keeps its shape until `polygon` cuts it)."""
    east_m, north_m = np.asarray(east_m, dtype=float), np.asarray(north_m, dtype=float)
    az = np.degrees(np.arctan2(east_m, north_m))
    lon, lat, _ = GEOD.fwd(np.full(east_m.shape, lon0), np.full(east_m.shape, lat0), az, np.hypot(east_m, north_m))
    lon = np.asarray(lon, dtype=float)
    return lon0 + (lon - lon0 + 180.0) % 360.0 - 180.0, np.asarray(lat, dtype=float)


def lonlat_offset(lon0: float, lat0: float, lon: float, lat: float) -> tuple[float, float]:
    """(east, north) metres of (lon, lat) from (lon0, lat0) along the geodesic."""
    az, _back, dist = GEOD.inv(lon0, lat0, lon, lat)
    return dist * math.sin(math.radians(az)), dist * math.cos(math.radians(az))


def ellipse_offsets(cov_en: Array, chi2: float = CHI2_2_95, n: int = RING_POINTS) -> tuple[Array, Array] | None:
    """(east, north) (n,) metres of the ellipse x' C^-1 x = chi2 of the (2, 2) east/north covariance C (m^2),
    counterclockwise; None when C is not a finite positive-definite matrix."""
    cov = np.asarray(cov_en, dtype=float)
    if cov.shape != (2, 2) or not np.all(np.isfinite(cov)):
        return None
    try:
        low = np.linalg.cholesky(0.5 * (cov + cov.T))  # positive diagonal: det > 0 keeps the turn counterclockwise
    except np.linalg.LinAlgError:
        return None
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    unit = np.vstack((np.cos(t), np.sin(t))) * math.sqrt(chi2)
    e, nn = low @ unit
    return e, nn


def circle_offsets(radius_m: float, n: int = RING_POINTS) -> tuple[Array, Array]:
    """(east, north) (n,) metres of a circle of `radius_m`, counterclockwise."""
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return radius_m * np.cos(t), radius_m * np.sin(t)


def _r(x: float) -> float:
    return round(float(x), DECIMALS) + 0.0  # + 0.0: never "-0.0"


def _clip(ring: list[tuple[float, float]], line: float, keep_below: bool) -> list[tuple[float, float]]:
    """Sutherland-Hodgman: the part of the closed polygon `ring` (lon, lat) on one side of the meridian `line`."""
    def inside(p: tuple[float, float]) -> bool:
        return p[0] <= line if keep_below else p[0] >= line

    out: list[tuple[float, float]] = []
    for i, cur in enumerate(ring):
        prev = ring[i - 1]
        if inside(cur) != inside(prev):
            f = (line - prev[0]) / (cur[0] - prev[0])
            out.append((line, prev[1] + f * (cur[1] - prev[1])))
        if inside(cur):
            out.append(cur)
    return out


def _closed(ring: list[tuple[float, float]], shift: float = 0.0) -> list[Position]:
    pts = [[_r(lon + shift), _r(lat)] for lon, lat in ring]
    return [*pts, pts[0]]


def polygon(lon: Array, lat: Array) -> Geometry:
    """A Polygon of the counterclockwise ring (N,) deg (continuous longitudes, not closed), or a MultiPolygon of its
    two parts where it crosses the antimeridian."""
    ring = list(zip(lon.tolist(), lat.tolist(), strict=True))
    hi, lo = max(lon), min(lon)
    if lo >= -180.0 and hi <= 180.0:
        return {"type": "Polygon", "coordinates": [_closed(ring)]}
    line = 180.0 if hi > 180.0 else -180.0
    below, above = _clip(ring, line, True), _clip(ring, line, False)
    shift_below, shift_above = (0.0, -360.0) if line > 0 else (360.0, 0.0)
    parts = [_closed(p, s) for p, s in ((below, shift_below), (above, shift_above)) if len(p) >= 3]
    return {"type": "MultiPolygon", "coordinates": [[p] for p in parts]}


def multipolygon(polygons: list[Geometry]) -> Geometry:
    """One MultiPolygon of Polygons and MultiPolygons."""
    coords: list[Any] = []
    for g in polygons:
        coords += [g["coordinates"]] if g["type"] == "Polygon" else g["coordinates"]
    return {"type": "MultiPolygon", "coordinates": coords}


def line(lon: npt.ArrayLike, lat: npt.ArrayLike) -> Geometry:
    """A LineString through (N,) positions deg (any longitudes), or a MultiLineString cut at each antimeridian
    crossing (a step of more than 180 deg in longitude is taken the short way, across it)."""
    lons = [float(x) for x in np.asarray(lon, dtype=float)]
    lats = [float(y) for y in np.asarray(lat, dtype=float)]
    parts: list[list[Position]] = [[]]
    for i, (x, y) in enumerate(zip(lons, lats, strict=True)):
        if i and abs(x - lons[i - 1]) > 180.0:
            px, py = lons[i - 1], lats[i - 1]
            edge = 180.0 if px > 0 else -180.0
            xu = x + 360.0 if px > 0 else x - 360.0  # x continued past the edge
            f = (edge - px) / (xu - px) if xu != px else 0.0
            yc = py + f * (y - py)
            parts[-1].append([_r(edge), _r(yc)])
            parts.append([[_r(-edge), _r(yc)]])
        parts[-1].append([_r(x), _r(y)])
    if len(parts) == 1:
        return {"type": "LineString", "coordinates": parts[0]}
    return {"type": "MultiLineString", "coordinates": parts}


def point(lon: float, lat: float) -> Geometry:
    return {"type": "Point", "coordinates": [_r(lon), _r(lat)]}


def feature(geometry: Geometry, name: str, style: dict[str, Any] | None = None, **properties: Any) -> dict[str, Any]:
    """A Feature: `name` (what a map shows on hover), `style` (Leaflet path options: color, weight, opacity,
    fillOpacity, dashArray) and any other properties."""
    props: dict[str, Any] = {"name": name, **properties}
    if style:
        props["style"] = style
    return {"type": "Feature", "geometry": geometry, "properties": props}


def collection(features: list[dict[str, Any]]) -> str:
    """The FeatureCollection of `features` as compact JSON text (what foxglove.GeoJSON carries)."""
    return json.dumps({"type": "FeatureCollection", "features": features}, separators=(",", ":"), allow_nan=False)

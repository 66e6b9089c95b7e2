"""The 95% region of an Estimate, as the map draws it (GeoJSON geometry) and as a plot reads it (its radii).

- One solution with a covariance: the ellipse x' C^-1 x <= 5.991 (chi-square, 2 dof, 95%) about the estimate, C the
  estimate's east/north covariance (m^2).
- Ambiguous (the mirror candidate fits as well): both candidates' ellipses, a MultiPolygon. The Estimate's covariance
  is the second moment of the even mixture of the two, C = (C1 + Cm + d d') / 2 with d the mirror's offset, so the
  candidates' mean covariance (C1 + Cm) / 2 = C - d d' / 2 is recovered exactly and drawn about each of them.
- Several places (an Estimate whose region_places holds more than one part: the posterior's 95% set is in pieces):
  a circle of each place's radius about its centre, a MultiPolygon, shape "places". A MultiPolygon of 1-4 discs
  says "here or there", which one ellipse over all of them cannot.
- Only a 95% radius: the circle of that radius. Neither: no region.

A region wider than MAX_REGION_M (or whose positions are not finite) is not drawn: it says nothing a map can show,
and the estimate's LocationFix still carries its covariance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from rssiloc.schemas.messages import Estimate
from rssiloc.services.runtime.foxglove.geojson import (
    CHI2_2_95,
    circle_offsets,
    ellipse_offsets,
    lonlat_offset,
    multipolygon,
    offsets_to_lonlat,
    polygon,
)

MAX_REGION_M = 1_000_000.0  # a 95% region 1000 km across locates nothing on a map


@dataclass(frozen=True)
class Region:
    """`shape` ellipse | mirror | places | circle; `geometry` GeoJSON; semi-axes of one candidate's 95% ellipse, m
    (places: the most probable place's disc)."""

    shape: str
    geometry: dict[str, Any]
    semi_major_m: float
    semi_minor_m: float


def covariance(est: Estimate) -> np.ndarray | None:
    """The estimate's (2, 2) east/north covariance, m^2, or None."""
    if est.cov_ee_m2 is None or est.cov_en_m2 is None or est.cov_nn_m2 is None:
        return None
    return np.array([[est.cov_ee_m2, est.cov_en_m2], [est.cov_en_m2, est.cov_nn_m2]])


def _semi_axes(cov: np.ndarray) -> tuple[float, float]:
    lam = np.clip(np.linalg.eigvalsh(cov), 0.0, None)
    return math.sqrt(CHI2_2_95 * lam[1]), math.sqrt(CHI2_2_95 * lam[0])


def _ring_at(lon: float, lat: float, offsets: tuple[np.ndarray, np.ndarray] | None) -> dict[str, Any] | None:
    if offsets is None or not np.all(np.isfinite(offsets)) or float(np.max(np.hypot(*offsets))) > MAX_REGION_M:
        return None
    ring = offsets_to_lonlat(lon, lat, *offsets)
    return polygon(*ring) if np.all(np.isfinite(ring)) else None


def circle_at(lon: float, lat: float, radius_m: float) -> dict[str, Any] | None:
    """The Polygon of a circle of `radius_m` about (lon, lat), or None when it is not drawable."""
    return _ring_at(lon, lat, circle_offsets(radius_m)) if 0 < radius_m <= MAX_REGION_M else None


def _ellipse_at(lon: float, lat: float, cov: np.ndarray) -> dict[str, Any] | None:
    return _ring_at(lon, lat, ellipse_offsets(cov))


def _places_region(est: Estimate) -> Region | None:
    """The "places" Region of an estimate with two or more region places (None when any is not drawable)."""
    places = est.region_places or ()
    if len(places) < 2:
        return None
    discs = [circle_at(p.lon, p.lat, p.radius_m) for p in places]
    if any(d is None for d in discs):
        return None
    top = max(places, key=lambda p: p.mass)
    return Region("places", multipolygon([d for d in discs if d is not None]), top.radius_m, top.radius_m)


def region_of(est: Estimate) -> Region | None:
    """The estimate's 95% region as the map draws it (the module docstring's rules, in that order), or None."""
    by_place = _places_region(est)
    if by_place is not None:
        return by_place
    cov = covariance(est)
    if cov is not None and float(np.max(np.abs(cov))) <= MAX_REGION_M**2:  # else sigma > 1000 km: nothing to draw
        if est.ambiguous and est.mirror_lat is not None and est.mirror_lon is not None:
            d = np.array(lonlat_offset(est.lon, est.lat, est.mirror_lon, est.mirror_lat))
            each = cov - 0.5 * np.outer(d, d)
            here, there = _ellipse_at(est.lon, est.lat, each), _ellipse_at(est.mirror_lon, est.mirror_lat, each)
            if here is not None and there is not None:
                return Region("mirror", multipolygon([here, there]), *_semi_axes(each))
        ellipse = _ellipse_at(est.lon, est.lat, cov)
        if ellipse is not None:
            return Region("ellipse", ellipse, *_semi_axes(cov))
    if est.radius95_m is not None and est.radius95_m > 0:
        circle = circle_at(est.lon, est.lat, est.radius95_m)
        if circle is not None:
            return Region("circle", circle, est.radius95_m, est.radius95_m)
    return None

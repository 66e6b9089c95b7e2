"""An estimate's 95% region for the report: the same region the live map's foxglove.GeoJSON carries.

The shape and its GeoJSON come from runtime.foxglove_region.region_of (one rule for Foxglove, the report's map and
its GeoJSON export): the covariance's 95% ellipse; for an ambiguous estimate, one ellipse about each of the mirror
pair (the candidates' mean covariance, cov - d d' / 2); only radius95_m: its circle; none (svd, paper): no region.
RFC 7946: [lon, lat] rounded to 1e-7 deg, exterior rings counter-clockwise, cut at the antimeridian. The report
draws the rings of that geometry, so what the page shows is what the export holds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from rssiloc.schemas.messages import Estimate
from rssiloc.services.runtime.foxglove.geojson import DECIMALS
from rssiloc.services.runtime.foxglove.region import region_of

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Region:
    """kind: ellipse | mirror | places | circle; geometry: its RFC 7946 Polygon or MultiPolygon; rings: the exterior
    rings as closed (lat (K,), lon (K,)) degrees, one per polygon."""

    kind: str
    geometry: dict[str, Any]
    rings: tuple[tuple[Array, Array], ...]


def region95(est: Estimate) -> Region | None:
    """The 95% region of `est`, or None when the estimate carries none."""
    found = region_of(est)
    if found is None:
        return None
    geometry = found.geometry
    polygons = [geometry["coordinates"]] if geometry["type"] == "Polygon" else geometry["coordinates"]
    rings = []
    for poly in polygons:
        ring = np.asarray(poly[0], dtype=float)
        rings.append((ring[:, 1], ring[:, 0]))
    return Region(found.shape, geometry, tuple(rings))


def round_coord(lon: float, lat: float) -> list[float]:
    """[lon, lat] rounded to 1e-7 deg, as every coordinate the report exports."""
    return [round(float(lon), DECIMALS) + 0.0, round(float(lat), DECIMALS) + 0.0]

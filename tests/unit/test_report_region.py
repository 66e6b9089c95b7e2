"""The report's 95% region: the estimate's covariance ellipse, the mirror pair when ambiguous, the
circle when only radius95_m is known; as GeoJSON, RFC 7946 polygons (right-hand rule) rounded to 1e-7 deg, cut at the
antimeridian. The shape is runtime.foxglove_region's (the live map's), read through the report's region95."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from rssiloc.schemas.messages import Estimate
from rssiloc.services.offline.report.region import region95
from rssiloc.services.runtime.geo.frame import LocalFrame

CHI2_2_95 = 5.991464547107979
RTOL = 2e-3  # the rings are the exported geometry, rounded to 1e-7 deg (~1 cm of axes of tens of metres)

pytestmark = pytest.mark.timeout(30)


def _est(lat: float = 40.8, lon: float = 29.36, **kw: Any) -> Estimate:
    return Estimate(t_ns=1, vehicle="v1", channel=0, site="gcs", method="ml", lat=lat, lon=lon, n_samples=100, **kw)


def _signed_area(ring: list[list[float]]) -> float:
    a = np.asarray(ring)
    return 0.5 * float(np.sum(a[:-1, 0] * a[1:, 1] - a[1:, 0] * a[:-1, 1]))


def _decimals_ok(coords: Any) -> bool:
    if isinstance(coords[0], float):
        return all(round(c, 7) == c for c in coords)
    return all(_decimals_ok(c) for c in coords)


def test_the_ellipse_is_the_covariance_at_the_95_percent_chi_square_level() -> None:
    cov = np.array([[900.0, 300.0], [300.0, 200.0]])
    est = _est(cov_ee_m2=900.0, cov_en_m2=300.0, cov_nn_m2=200.0, radius95_m=70.0)
    region = region95(est)
    assert region is not None and region.kind == "ellipse" and len(region.rings) == 1
    lat, lon = region.rings[0]
    x, y = LocalFrame(est.lat, est.lon).to_local(lat, lon)
    e = np.stack([x, y])
    d2 = np.einsum("in,ij,jn->n", e, np.linalg.inv(cov), e)
    np.testing.assert_allclose(d2, CHI2_2_95, rtol=RTOL)  # every vertex on the 95% contour
    assert lat[0] == lat[-1] and lon[0] == lon[-1]
    assert region.geometry["type"] == "Polygon"


def test_the_mirror_pair_is_one_ellipse_about_each_candidate() -> None:
    frame = LocalFrame(40.8, 29.36)
    mlat, mlon = frame.to_geodetic([120.0], [-80.0])
    own = np.array([[400.0, 0.0], [0.0, 100.0]])
    d = np.array([120.0, -80.0])
    mix = own + 0.5 * np.outer(d, d)  # ml's covariance of an ambiguous fit: 0.5 (C + C_m + d d'), C = C_m = own
    est = _est(cov_ee_m2=mix[0, 0], cov_en_m2=mix[0, 1], cov_nn_m2=mix[1, 1], radius95_m=200.0, ambiguous=True,
               mirror_lat=float(mlat[0]), mirror_lon=float(mlon[0]))
    region = region95(est)
    assert region is not None and region.kind == "mirror" and len(region.rings) == 2
    centres: list[np.ndarray] = [np.zeros(2), d]
    for (lat, lon), centre in zip(region.rings, centres, strict=True):
        x, y = frame.to_local(lat, lon)
        e = np.stack([x - centre[0], y - centre[1]])
        np.testing.assert_allclose(np.einsum("in,ij,jn->n", e, np.linalg.inv(own), e), CHI2_2_95, rtol=RTOL)
    geometry = region.geometry
    assert geometry["type"] == "MultiPolygon" and len(geometry["coordinates"]) == 2


def test_only_a_radius_gives_its_circle_and_no_uncertainty_gives_no_region() -> None:
    est = _est(radius95_m=50.0)
    region = region95(est)
    assert region is not None and region.kind == "circle"
    lat, lon = region.rings[0]
    x, y = LocalFrame(est.lat, est.lon).to_local(lat, lon)
    np.testing.assert_allclose(np.hypot(x, y), 50.0, atol=0.02)
    assert region95(_est()) is None  # svd, paper: nothing to draw


@pytest.mark.parametrize("lat", [40.8, -33.9, 78.2, 89.5])
def test_geojson_polygon_is_counter_clockwise_closed_and_rounded(lat: float) -> None:
    est = _est(lat=lat, lon=29.360000012345678, cov_ee_m2=900.0, cov_en_m2=-250.0, cov_nn_m2=400.0)
    region = region95(est)
    assert region is not None
    geometry = region.geometry
    assert geometry["type"] == "Polygon"
    ring = geometry["coordinates"][0]
    assert ring[0] == ring[-1] and len(ring) >= 4
    assert _signed_area(ring) > 0  # RFC 7946: exterior rings counter-clockwise
    assert _decimals_ok(geometry["coordinates"])
    lon, la = np.asarray(ring).T
    np.testing.assert_allclose([lon.mean(), la.mean()], [est.lon, est.lat], atol=5e-3)


def test_a_region_across_the_antimeridian_is_cut_into_two_counter_clockwise_parts() -> None:
    est = _est(lat=-16.5, lon=179.9999, cov_ee_m2=2500.0, cov_en_m2=0.0, cov_nn_m2=2500.0)
    region = region95(est)
    assert region is not None
    geometry = region.geometry
    assert geometry["type"] == "MultiPolygon"
    parts = geometry["coordinates"]
    assert len(parts) == 2
    for polygon in parts:
        ring = polygon[0]
        lons = [p[0] for p in ring]
        assert ring[0] == ring[-1] and _signed_area(ring) > 0
        assert all(-180.0 <= v <= 180.0 for v in lons)
        assert max(lons) - min(lons) < 1.0  # neither part spans the world
    edges = sorted(v for polygon in parts for v in (min(p[0] for p in polygon[0]), max(p[0] for p in polygon[0])))
    assert edges[0] == -180.0 or edges[-1] == 180.0

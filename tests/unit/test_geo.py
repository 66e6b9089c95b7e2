"""Local metric frames: round trips, agreement with the WGS84 geodesic, high latitude and the antimeridian."""

from __future__ import annotations

import numpy as np
import pytest

from rssiloc.services.runtime.geo.frame import (
    LocalFrame,
    circular_mean_deg,
    geodesic_distance_m,
    haversine_m,
    offset_deg,
)

SITES = [(40.806, 29.359), (69.65, 18.96), (-16.5, 179.95), (0.0, -179.99), (-77.8, 166.7)]


@pytest.mark.parametrize(("lat0", "lon0"), SITES)
def test_round_trip_and_distances_agree_with_the_geodesic(lat0: float, lon0: float) -> None:
    rng = np.random.default_rng(7)
    east, north = rng.uniform(-5000, 5000, 200), rng.uniform(-5000, 5000, 200)
    lat, lon = offset_deg(lat0, lon0, east, north)
    frame = LocalFrame.centred_on(lat, lon)
    x, y = frame.to_local(lat, lon)
    back_lat, back_lon = frame.to_geodetic(x, y)
    assert np.allclose(back_lat, lat, atol=1e-9)
    assert np.allclose(((back_lon - lon + 180) % 360) - 180, 0, atol=1e-9)
    planar = np.hypot(x[1:] - x[:-1], y[1:] - y[:-1])
    geodesic = geodesic_distance_m(lat[1:], lon[1:], lat[:-1], lon[:-1])
    # tmerc scale error within 10 km of the centre is < 1e-6 relative; allow 1e-4
    assert np.allclose(planar, geodesic, rtol=1e-4)


def test_antimeridian_centre_is_the_circular_mean() -> None:
    assert circular_mean_deg([179.0, -179.0]) == pytest.approx(180.0, abs=1e-9) or \
        circular_mean_deg([179.0, -179.0]) == pytest.approx(-180.0, abs=1e-9)
    assert circular_mean_deg([10.0, 20.0]) == pytest.approx(15.0)


def test_haversine_is_close_to_the_geodesic() -> None:
    # a sphere differs from the ellipsoid by up to ~0.5 %
    d_h = haversine_m(40.8, 29.36, 40.81, 29.37)
    d_g = geodesic_distance_m(40.8, 29.36, 40.81, 29.37)
    assert float(d_h) == pytest.approx(float(d_g), rel=5e-3)
    assert float(haversine_m(0, 0, 0, 1)) == pytest.approx(6_371_008.8 * np.pi / 180, rel=1e-12)


def test_frame_refuses_a_centre_off_the_globe() -> None:
    for lat0, lon0 in ((90.5, 0.0), (float("nan"), 0.0), (0.0, 181.0)):
        with pytest.raises(ValueError):
            LocalFrame(lat0, lon0)

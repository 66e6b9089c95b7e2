"""The report map's latitude/longitude labels: each graticule line is where its label says, checked
against a known point, at mid and high latitude and across the antimeridian."""

from __future__ import annotations

import numpy as np
import pytest

from rssiloc.services.offline.report.graticule import edge_ticks, format_lat, format_lon, graticule
from rssiloc.services.runtime.geo.frame import LocalFrame

pytestmark = pytest.mark.timeout(30)


def _value(label: str) -> float:
    """'40.805°N' -> 40.805, '29.36°W' -> -29.36, '180°' -> 180."""
    number, hemi = label.split("°")
    return float(number) * (-1.0 if hemi in ("S", "W") else 1.0)


def test_the_lines_through_a_known_point_carry_its_latitude_and_longitude() -> None:
    # the frame is centred elsewhere; the known point 40.805 N 29.365 E lies inside a 2 km view
    frame = LocalFrame(40.8062, 29.3618)
    known_x, known_y = frame.to_local([40.805], [29.365])
    xlim = (float(known_x[0]) - 900.0, float(known_x[0]) + 1100.0)
    ylim = (float(known_y[0]) - 800.0, float(known_y[0]) + 1000.0)
    lines = graticule(frame, xlim, ylim)
    lat_lines = {line.label: line for line in lines if line.kind == "lat"}
    lon_lines = {line.label: line for line in lines if line.kind == "lon"}
    assert "40.805°N" in lat_lines and "29.365°E" in lon_lines
    for line in lines:  # every line is exactly its labelled value
        lat, lon = frame.to_geodetic(line.x, line.y)
        values = lat if line.kind == "lat" else lon
        np.testing.assert_allclose(values, _value(line.label), atol=1e-9)
        assert line.value_deg == pytest.approx(_value(line.label), abs=1e-12)
    # the two lines cross at the known point: its parallel passes through it, and so does its meridian
    par, mer = lat_lines["40.805°N"], lon_lines["29.365°E"]
    order = np.argsort(par.x)
    assert float(np.interp(known_x[0], par.x[order], par.y[order])) == pytest.approx(known_y[0], abs=0.05)
    order = np.argsort(mer.y)
    assert float(np.interp(known_y[0], mer.y[order], mer.x[order])) == pytest.approx(known_x[0], abs=0.05)
    assert 3 <= len(lat_lines) <= 6 and 3 <= len(lon_lines) <= 6
    # the edge ticks are where the lines meet the right (latitude) and top (longitude) edges
    for pos, label in edge_ticks(lines, xlim, ylim, "lat"):
        lat, _ = frame.to_geodetic([xlim[1]], [pos])
        assert lat[0] == pytest.approx(_value(label), abs=1e-7)
    for pos, label in edge_ticks(lines, xlim, ylim, "lon"):
        _, lon = frame.to_geodetic([pos], [ylim[1]])
        assert lon[0] == pytest.approx(_value(label), abs=1e-7)


def test_labels_across_the_antimeridian_and_at_high_latitude() -> None:
    frame = LocalFrame(-16.5, 179.9995)
    lines = graticule(frame, (-2000.0, 2000.0), (-2000.0, 2000.0))
    lon_labels = [line.label for line in lines if line.kind == "lon"]
    assert "180.00°" in lon_labels or "180.000°" in lon_labels
    assert any(label.endswith("W") for label in lon_labels) and any(label.endswith("E") for label in lon_labels)
    for line in lines:
        lat, lon = frame.to_geodetic(line.x, line.y)
        if line.kind == "lon":
            wrapped = (lon - _value(line.label) + 180.0) % 360.0 - 180.0
            np.testing.assert_allclose(wrapped, 0.0, atol=1e-9)
        else:
            np.testing.assert_allclose(lat, _value(line.label), atol=1e-9)
    polar = graticule(LocalFrame(78.9, 11.9), (-3000.0, 3000.0), (-3000.0, 3000.0))
    assert {line.kind for line in polar} == {"lat", "lon"}  # meridians converge: still labelled


def test_formats() -> None:
    assert format_lat(-33.85, 2) == "33.85°S" and format_lat(0.0, 1) == "0.0°"
    assert format_lon(-0.5, 1) == "0.5°W" and format_lon(180.0, 0) == "180°" and format_lon(-180.0, 0) == "180°"
    assert format_lon(181.25, 2) == "178.75°W"

"""The planner's geofence: GeoJSON parsing (Polygon, Feature, FeatureCollection, holes, no-go features, bad files)
and containment of points, paths and loiter circles against closed forms in the fence's own metric frame."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rssiloc.services.planner.__main__ import main
from rssiloc.services.runtime.geo.fence import (
    Fence,
    FenceError,
    _even_odd,
    _segment_segment_distance,
    load_fence,
    parse_fence,
)
from rssiloc.services.runtime.geo.frame import LocalFrame

LAT0, LON0 = 40.8, 29.36
HALF = 500.0  # the test square's half side, m


def ring_at(lat0: float, lon0: float, xy: list[tuple[float, float]]) -> list[list[float]]:
    """A closed [lon, lat] ring of local (x, y) metres about (lat0, lon0)."""
    lat, lon = LocalFrame(lat0, lon0).to_geodetic([p[0] for p in xy], [p[1] for p in xy])
    pts = [[float(o), float(a)] for a, o in zip(lat, lon, strict=True)]
    return [*pts, pts[0]]


SQUARE = [(-HALF, -HALF), (HALF, -HALF), (HALF, HALF), (-HALF, HALF)]
HOLE = [(-100.0, -100.0), (100.0, -100.0), (100.0, 100.0), (-100.0, 100.0)]


def polygon(*rings: list[tuple[float, float]], lat0: float = LAT0, lon0: float = LON0) -> dict[str, Any]:
    return {"type": "Polygon", "coordinates": [ring_at(lat0, lon0, r) for r in rings]}


def square_fence(*holes: list[tuple[float, float]]) -> Fence:
    return parse_fence(polygon(SQUARE, *holes))


def centred(f: Fence, xy: Any) -> Any:
    """Points about the square's own centre in the fence's frame (which is centred on the corners' mean latitude:
    17 mm off the square's centre here)."""
    ring = f.rings_xy[0]
    return np.asarray(xy, dtype=float) + (ring.min(axis=0) + ring.max(axis=0)) / 2


def test_polygon_feature_collection_parse_alike() -> None:
    geom = polygon(SQUARE, HOLE)
    feature = {"type": "Feature", "properties": {"name": "box"}, "geometry": geom}
    marker = {"type": "Feature", "properties": {}, "geometry": {"type": "Point", "coordinates": [LON0, LAT0]}}
    coll = {"type": "FeatureCollection", "features": [marker, feature]}
    multi = {"type": "MultiPolygon", "coordinates": [geom["coordinates"]]}
    fences = [parse_fence(o) for o in (geom, feature, coll, multi)]
    for f in fences:
        assert len(f.rings_xy) == 2
        np.testing.assert_allclose(f.rings_xy[0], fences[0].rings_xy[0], atol=1e-9)
    assert fences[2].ignored == 1
    # the frame is centred on the fence: the square's corners are +-500 m to a few centimetres
    np.testing.assert_allclose(np.abs(fences[0].rings_xy[0][:-1]), HALF, atol=0.05)
    np.testing.assert_allclose(np.abs(centred(fences[0], fences[0].rings_xy[0]) - 2 * centred(fences[0], [0, 0])),
                               HALF, atol=1e-3)


def test_no_go_feature_is_a_hole() -> None:
    fence = {"type": "Feature", "properties": {}, "geometry": polygon(SQUARE)}
    no_go = {"type": "Feature", "properties": {"rssiloc": "no-go"}, "geometry": polygon(HOLE)}
    f = parse_fence({"type": "FeatureCollection", "features": [no_go, fence]})
    h = square_fence(HOLE)
    for x, y, inside in ((0.0, 0.0, False), (300.0, 0.0, True), (600.0, 0.0, False)):
            assert f.points_inside_xy(centred(f, [[x, y]]))[0] == inside == h.points_inside_xy(centred(h, [[x, y]]))[0]


def test_points_and_margin_closed_form() -> None:
    f = square_fence(HOLE)
    xs = np.linspace(-700, 700, 57)
    rel = np.array([(x, y) for x in xs for y in xs])
    in_square = (np.abs(rel) < HALF).all(axis=1)
    in_hole = (np.abs(rel) < 100.0).all(axis=1)
    near_edge = (np.abs(np.abs(rel) - HALF) < 0.01).any(axis=1) | (np.abs(np.abs(rel) - 100) < 0.01).any(axis=1)
    inside = f.points_inside_xy(centred(f, rel))
    np.testing.assert_array_equal(inside[~near_edge], (in_square & ~in_hole)[~near_edge])
    # margin: distance to the nearest edge of square or hole, closed form for points between them
    p = np.array([[300.0, 0.0], [480.0, 0.0], [120.0, 0.0], [0.0, 130.0]])
    dist = np.array([200.0, 20.0, 20.0, 30.0])
    for m in (5.0, 19.99, 20.01, 29.99, 30.01, 150.0):
        np.testing.assert_array_equal(f.points_inside_xy(centred(f, p), m), dist >= m)


def test_segments_closed_form() -> None:
    f = square_fence(HOLE)
    s = centred(f, [[200.0, -300.0], [200.0, -300.0], [-300.0, 0.0], [-300.0, 300.0]])
    e = centred(f, [[200.0, 300.0], [200.0, 600.0], [300.0, 0.0], [300.0, 300.0]])
    # a leg beside the hole (100 m clear of it), one leaving the fence, one through the hole, one 200 m from the edge
    assert f.segments_inside_xy(s, e).tolist() == [True, False, False, True]
    assert f.segments_inside_xy(s[3:4], e[3:4], 199.99)[0]
    assert not f.segments_inside_xy(s[3:4], e[3:4], 200.01)[0]
    assert f.segments_inside_xy(s[:1], e[:1], 99.99)[0] and not f.segments_inside_xy(s[:1], e[:1], 100.01)[0]
    # a leg that grazes the hole's corner touches it: refused at margin 0
    assert not f.segments_inside_xy(centred(f, [[-300.0, -300.0]]), f.rings_xy[1][:1])[0]


def test_circles_closed_form() -> None:
    f = square_fence(HOLE)
    c = centred(f, [[300.0, 300.0], [300.0, 0.0], [0.0, 0.0]])
    room = np.array([200.0, 200.0, 0.0])  # to the nearest boundary (the fence's edge, the hole's, inside the hole)
    for m in (0.0, 10.0):
        np.testing.assert_array_equal(f.circles_inside_xy(c, room - m - 0.01, m), [True, True, False])
        np.testing.assert_array_equal(f.circles_inside_xy(c, room - m + 0.01, m), [False, False, False])
    # degrees: the same circle through contains_circle
    lat, lon = f.frame.to_geodetic(c[:1, 0], c[:1, 1])
    assert f.contains_circle(float(lat[0]), float(lon[0]), 199.5)
    assert not f.contains_circle(float(lat[0]), float(lon[0]), 200.5)
    assert not f.contains_circle(float("nan"), float(lon[0]), 1.0)


def test_contains_path_in_degrees() -> None:
    f = square_fence(HOLE)
    xy = centred(f, [[-300.0, -300.0], [300.0, -300.0], [300.0, 300.0], [0.0, 0.0]])
    lat, lon = f.frame.to_geodetic(xy[:, 0], xy[:, 1])
    pts = list(zip(lat.tolist(), lon.tolist(), strict=True))
    assert f.contains_path(pts[:3])  # around the hole
    assert not f.contains_path([pts[0], pts[2]])  # the diagonal crosses the hole
    assert not f.contains_path(pts[3:])  # a single point in the hole
    assert not f.contains_path([])


@pytest.mark.parametrize(("lat0", "lon0"), [(78.2, 15.6), (-16.5, 179.999), (0.0, -180.0)])
def test_high_latitude_and_antimeridian(lat0: float, lon0: float) -> None:
    f = parse_fence(polygon(SQUARE, lat0=lat0, lon0=lon0))
    lat, lon = LocalFrame(lat0, lon0).to_geodetic([0.0, 450.0, 550.0], [0.0, -450.0, 0.0])
    inside = [f.contains_point(float(a), float(o)) for a, o in zip(lat, lon, strict=True)]
    assert inside == [True, True, False]
    assert np.abs(f.rings_xy[0]).max() < HALF + 1.0


def bad(obj: Any) -> str:
    with pytest.raises(FenceError) as err:
        parse_fence(obj)
    msg = str(err.value)
    assert "\n" not in msg and msg
    return msg


def test_bad_geometries_say_why() -> None:
    sq = ring_at(LAT0, LON0, SQUARE)
    assert "Point" in bad({"type": "Point", "coordinates": [1, 2]})
    assert "not closed" in bad({"type": "Polygon", "coordinates": [sq[:-1]]})
    assert "at least 4" in bad({"type": "Polygon", "coordinates": [[sq[0], sq[1], sq[0]]]})
    assert "swapped" in bad({"type": "Polygon", "coordinates": [[[p[1], p[0] + 100] for p in sq]]})
    bow = ring_at(LAT0, LON0, [(-HALF, -HALF), (HALF, HALF), (HALF, -HALF), (-HALF, HALF)])
    assert "crosses" in bad({"type": "Polygon", "coordinates": [bow]})
    outside = ring_at(LAT0, LON0, [(600.0, 0.0), (700.0, 0.0), (700.0, 100.0)])
    assert "not inside" in bad({"type": "Polygon", "coordinates": [sq, outside]})
    assert "crosses" in bad({"type": "Polygon", "coordinates": [sq, ring_at(LAT0, LON0, [(400.0, 0.0), (600.0, 0.0),
                                                                                         (600.0, 100.0)])]})
    one = {"type": "Feature", "properties": None, "geometry": polygon(SQUARE)}
    two = {"type": "FeatureCollection", "features": [one, one]}
    assert "found 2" in bad(two)
    assert "found 0" in bad({"type": "FeatureCollection", "features": []})
    assert "2 parts" in bad({"type": "MultiPolygon", "coordinates": [[sq], [sq]]})
    assert "finite" in bad({"type": "Polygon", "coordinates": [[[math.nan, 1.0], *sq[1:]]]})
    assert "numbers" in bad({"type": "Polygon", "coordinates": [[[True, 1.0], *sq[1:]]]})
    assert "no area" in bad({"type": "Polygon", "coordinates": [[[29.0, 40.0], [29.001, 40.0], [29.002, 40.0],
                                                                 [29.0, 40.0]]]})
    big = [(-60_000.0, -60_000.0), (60_000.0, -60_000.0), (0.0, 60_000.0)]
    assert "km" in bad({"type": "Polygon", "coordinates": [ring_at(LAT0, LON0, big)]})
    assert "no geometry" in bad({"type": "Feature", "properties": {}, "geometry": None})
    assert "GeoJSON object" in bad([1, 2])


def test_bad_files_exit_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    files = {"missing.json": None, "text.json": b"not json", "latin1.json": b"\xff\xfe{}",
             "point.json": json.dumps({"type": "Point", "coordinates": [0, 0]}).encode()}
    for name, content in files.items():
        path = tmp_path / name
        if content is not None:
            path.write_bytes(content)
        with pytest.raises(FenceError):
            load_fence(path)
        code = main(["--vehicle", "v1", "--fence", str(path), "--airframe", "multirotor"])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and err.startswith("rssiloc planner: error: fence"), err
    good = tmp_path / "good.geojson"
    good.write_text(json.dumps(polygon(SQUARE)))
    assert len(load_fence(good).rings_xy) == 1


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda kids: st.lists(kids, max_size=6) | st.dictionaries(
        st.sampled_from(["type", "coordinates", "features", "geometry", "properties", "rssiloc"]) | st.text(max_size=4),
        kids, max_size=5),
    max_leaves=40)
geo_types = st.sampled_from(["Polygon", "MultiPolygon", "Feature", "FeatureCollection", "Point"])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=geo_types, body=json_values, coords=st.lists(st.lists(st.lists(st.floats(-200, 200), min_size=0,
                                                                           max_size=3), max_size=6), max_size=3))
def test_fuzz_parse_fence_raises_only_fence_error(kind: str, body: Any, coords: Any) -> None:
    """Any JSON is a Fence or a one-line FenceError, never another exception."""
    for obj in (body, {"type": kind, "coordinates": coords, "geometry": body, "features": body},
                {"type": kind, "coordinates": [coords], "features": [{"type": "Feature", "geometry": body}]}):
        try:
            f = parse_fence(obj)
        except FenceError as exc:
            assert "\n" not in str(exc)
        else:
            assert isinstance(f, Fence) and f.rings_xy[0].shape[1] == 2


@settings(max_examples=200, deadline=None)
@given(pts=st.lists(st.floats(-700.0, 700.0), min_size=4, max_size=4), snap=st.booleans())
def test_a_segment_at_margin_0_by_intersection_equals_by_distance(pts: list[float], snap: bool) -> None:
    """Issue 24: at margin 0 a segment is tested by intersection alone (cheaper); the second implementation is the
    distance definition (both ends inside, least distance to every edge > 0). Snapped ends land on edges and
    corners exactly (touching is outside)."""
    if snap:
        pts = [float(np.clip(round(v / 100.0) * 100.0, -HALF, HALF)) for v in pts]
    fence = square_fence(HOLE)
    s, e = np.array([pts[:2]]), np.array([pts[2:]])
    a, b = fence.edges
    by_distance = bool(_even_odd(s, a, b)[0] and _even_odd(e, a, b)[0]
                       and _segment_segment_distance(s, e, a, b).min() > 0.0)
    assert bool(fence.segments_inside_xy(s, e)[0]) == by_distance

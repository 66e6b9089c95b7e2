"""The field's files (issue 26 item 7): fences in from QGroundControl .plan, Mission Planner .poly/.fen and KML/KMZ;
the report's map out as KML/KMZ (read back by fastkml, an independent KML parser) and the ground search as a QGC
.plan / Mission Planner .waypoints (read back as QGC and Mission Planner read them)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
from fastkml import Document, Placemark
from fastkml import kml as fastkml
from hypothesis import given, settings
from hypothesis import strategies as st

from rssiloc.schemas.messages import Estimate
from rssiloc.services.offline.report.ground_plan import mp_waypoints, qgc_plan, search_points
from rssiloc.services.offline.report.kml import kml_document, kmz_archive
from rssiloc.services.runtime.geo.fence import FenceError, load_fence, parse_fence
from rssiloc.services.runtime.geo.fence_formats import circle_ring, fence_geojson

# a 400 x 400 m box near AERPAW's Lake Wheeler field (lat, lon corners) and a no-go square inside it
BOX = [(35.7256, -78.6982), (35.7256, -78.6938), (35.7292, -78.6938), (35.7292, -78.6982)]
HOLE = [(35.7270, -78.6965), (35.7276, -78.6965), (35.7276, -78.6955), (35.7270, -78.6955)]
CENTRE = (35.7274, -78.6960)


def check_box(obj: object, holes: int = 0) -> None:
    fence = parse_fence(obj)
    assert fence.contains_point(*CENTRE) is not (holes > 0)
    assert not fence.contains_point(35.7300, -78.6960)  # north of the box
    assert len(fence.rings_xy) == 1 + holes


def test_qgc_plan_with_an_exclusion_polygon_and_circle() -> None:
    plan = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "geoFence": {"version": 2, "polygons": [
                {"inclusion": True, "polygon": [list(p) for p in BOX], "version": 1},
                {"inclusion": False, "polygon": [list(p) for p in HOLE], "version": 1}],
                "circles": [{"inclusion": False, "circle": {"center": [35.7262, -78.6975], "radius": 20.0},
                             "version": 1}]},
            "mission": {"items": [], "version": 2}, "rallyPoints": {"points": [], "version": 2}}
    check_box(fence_geojson(json.dumps(plan).encode(), ".plan"), holes=2)


def test_qgc_plan_needs_exactly_one_inclusion_fence() -> None:
    plan = {"fileType": "Plan", "geoFence": {"polygons": [], "circles": []}}
    with pytest.raises(ValueError, match="0 inclusion fences"):
        fence_geojson(json.dumps(plan).encode(), ".plan")
    with pytest.raises(ValueError, match="not a QGroundControl plan"):
        fence_geojson(b'{"type": "Polygon"}', ".plan")


def test_mission_planner_poly_and_legacy_fen() -> None:
    poly = "# saved by Mission Planner\n" + "".join(f"{a} {o}\n" for a, o in [*BOX, BOX[0]])
    check_box(fence_geojson(poly.encode(), ".poly"))
    fen = f"{CENTRE[0]} {CENTRE[1]}\n" + "".join(f"{a}\t{o}\n" for a, o in [*BOX, BOX[0]])  # return point first
    check_box(fence_geojson(fen.encode(), ".fen"))
    with pytest.raises(ValueError, match="line 2: expected 'lat lon'"):
        fence_geojson(b"35.7 -78.6\nfence here\n", ".poly")


def kml_polygon(outer: list[tuple[float, float]], inner: list[tuple[float, float]] | None = None,
                name: str = "flight box") -> str:
    def ring(pts: list[tuple[float, float]]) -> str:
        return " ".join(f"{o},{a},0" for a, o in [*pts, pts[0]])
    inner_xml = (f"<innerBoundaryIs><LinearRing><coordinates>{ring(inner)}</coordinates></LinearRing>"
                 "</innerBoundaryIs>") if inner else ""
    return (f"<Placemark><name>{name}</name><Polygon><outerBoundaryIs><LinearRing><coordinates>{ring(outer)}"
            f"</coordinates></LinearRing></outerBoundaryIs>{inner_xml}</Polygon></Placemark>")


def test_kml_and_kmz_fences() -> None:
    doc = ('<?xml version="1.0" encoding="UTF-8"?><kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
           + kml_polygon(BOX, HOLE) + "</Document></kml>").encode()
    check_box(fence_geojson(doc, ".kml"), holes=1)
    check_box(fence_geojson(kmz_archive(doc), ".kmz"), holes=1)
    two = ('<kml xmlns="http://www.opengis.net/kml/2.2"><Document>' + kml_polygon(BOX)
           + kml_polygon(HOLE, name="no-go: the barn") + "</Document></kml>").encode()
    check_box(fence_geojson(two, ".kml"), holes=1)
    with pytest.raises(ValueError, match="not KML"):
        fence_geojson(b"<kml", ".kml")
    with pytest.raises(ValueError, match="not a KMZ"):
        fence_geojson(b"PK-not-a-zip", ".kmz")


def test_a_qgc_circle_is_a_polygon_of_its_radius() -> None:
    ring = circle_ring(35.7274, -78.6960, 100.0)
    lat0 = math.radians(35.7274)
    r = [math.hypot((lo + 78.6960) * 111_195 * math.cos(lat0), (la - 35.7274) * 111_195) for lo, la in ring]
    assert min(r) == pytest.approx(100.0, rel=2e-3) and max(r) == pytest.approx(100.0, rel=2e-3)


def report_like() -> dict[str, object]:
    region = [[o, a] for a, o in [*HOLE, HOLE[0]]]
    return {"type": "FeatureCollection", "features": [
        {"type": "Feature", "geometry": {"type": "LineString", "coordinates": [[o, a] for a, o in BOX]},
         "properties": {"kind": "track", "channel": 0}},
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [CENTRE[1], CENTRE[0]]},
         "properties": {"kind": "estimate", "method": "ml", "channel": 0, "radius95_m": 31.5}},
        {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [region]},
         "properties": {"kind": "region95", "method": "ml", "channel": 0}}]}


def test_the_report_as_kml_reads_back_with_fastkml(tmp_path: Path) -> None:
    doc = kml_document(report_like(), "test")
    parsed = fastkml.KML.from_string(doc)  # type: ignore[arg-type]  # lxml takes the bytes (the XML declaration)
    (document,) = parsed.features
    assert isinstance(document, Document)
    marks: list[Any] = [m for m in document.features if isinstance(m, Placemark)]  # fastkml types geometry loosely
    assert [m.name for m in marks] == ["track 0", "estimate ml 0", "region95 ml 0"]
    assert marks[1].geometry.x == pytest.approx(CENTRE[1]) and marks[1].geometry.y == pytest.approx(CENTRE[0])
    assert len(list(marks[2].geometry.exterior.coords)) == 5
    # and our own fence reader takes the region back as a polygon
    (tmp_path / "r.kmz").write_bytes(kmz_archive(doc))
    assert fence_geojson((tmp_path / "r.kmz").read_bytes(), ".kmz")["features"][0]["geometry"]["type"] == "Polygon"


def estimate() -> Estimate:
    return Estimate(t_ns=10**18, vehicle="v1", channel=0, site="gcs", method="ml", lat=CENTRE[0], lon=CENTRE[1],
                    n_samples=100, radius95_m=30.0)


def test_the_ground_search_as_a_qgc_plan_and_mp_waypoints() -> None:
    region = [[o, a] for a, o in [*HOLE, HOLE[0]]]
    pts = search_points([estimate()], {0: region})
    assert pts[0] == CENTRE and len(pts) == 1 + 4
    plan = qgc_plan(pts, [[o, a] for a, o in [*BOX, BOX[0]]])
    # as QGroundControl reads a plan: fileType, mission items with params[4:6] = lat, lon, the geoFence back in
    assert plan["fileType"] == "Plan" and plan["mission"]["version"] == 2
    items = plan["mission"]["items"]
    assert [(i["params"][4], i["params"][5]) for i in items] == pts and all(i["command"] == 16 for i in items)
    check_box(fence_geojson(json.dumps(plan).encode(), ".plan"))  # the fence round-trips through our reader
    text = mp_waypoints(pts)
    lines = text.splitlines()
    assert lines[0] == "QGC WPL 110" and len(lines) == 2 + len(pts)
    cols = [ln.split("\t") for ln in lines[1:]]
    assert all(len(c) == 12 for c in cols) and [int(c[0]) for c in cols] == list(range(len(pts) + 1))
    assert (float(cols[1][8]), float(cols[1][9])) == pytest.approx(CENTRE)


@pytest.mark.parametrize("suffix", [".plan", ".poly", ".kmz"])
def test_load_fence_reads_a_ground_stations_file(suffix: str, tmp_path: Path) -> None:
    path = tmp_path / f"box{suffix}"
    if suffix == ".plan":
        path.write_text(json.dumps({"fileType": "Plan", "geoFence": {"polygons": [
            {"inclusion": True, "polygon": [list(p) for p in BOX]}]}}))
    elif suffix == ".poly":
        path.write_text("".join(f"{a} {o}\n" for a, o in BOX))
    else:
        path.write_bytes(kmz_archive(('<kml xmlns="http://www.opengis.net/kml/2.2"><Document>' + kml_polygon(BOX)
                                      + "</Document></kml>").encode()))
    fence = load_fence(path)
    assert fence.contains_point(*CENTRE) and not fence.contains_point(35.7300, -78.6960)


@settings(max_examples=200, deadline=None)
@given(data=st.binary(max_size=400) | st.text(max_size=400).map(str.encode),
       suffix=st.sampled_from([".plan", ".poly", ".fen", ".kml", ".kmz"]))
def test_any_bytes_give_a_fence_or_a_fence_error(data: bytes, suffix: str) -> None:
    """The decoders never raise anything but the one-line FenceError through load_fence (fuzzed)."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"f{suffix}"
        path.write_bytes(data)
        try:
            load_fence(path)
        except FenceError as exc:
            assert "\n" not in str(exc) and str(exc).startswith("fence ")

"""Fences from the field's ground-station files, as the GeoJSON the planner's fence reads (RFC 7946: [lon, lat]).

Entry: `fence_geojson(data, suffix)`: .plan, .poly, .fen, .kml/.kmz; anything else is read as GeoJSON.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from typing import Any
from xml.etree import ElementTree

CIRCLE_VERTICES = 64  # a QGC fence circle as a polygon: at 1 km radius the chord error is 1.2 m
EARTH_RADIUS_M = 6_371_008.8
KML_NS = "{http://www.opengis.net/kml/2.2}"
SUFFIXES = (".plan", ".poly", ".fen", ".kml", ".kmz")
MAX_KMZ_BYTES = 10 * 1024 * 1024  # the fence's own file limit, for the KML inside a KMZ too


def fence_geojson(data: bytes, suffix: str) -> Any:
    """The GeoJSON object of a fence file's bytes by its suffix (.plan, .poly, .fen, .kml, .kmz; else GeoJSON)."""
    suffix = suffix.lower()
    if suffix == ".plan":
        return from_qgc_plan(json.loads(data))
    if suffix in (".poly", ".fen"):
        return from_mission_planner(data.decode("utf-8-sig", errors="strict"), legacy_fen=suffix == ".fen")
    if suffix == ".kmz":
        return from_kml(kml_of_kmz(data))
    if suffix == ".kml":
        return from_kml(data)
    return json.loads(data)


def _closed(ring_lonlat: list[list[float]]) -> list[list[float]]:
    return ring_lonlat if ring_lonlat and ring_lonlat[0] == ring_lonlat[-1] else [*ring_lonlat, ring_lonlat[0]]


def _collection(fence: list[list[float]], no_go: list[list[list[float]]]) -> dict[str, Any]:
    """A FeatureCollection: the fence polygon, then each no-go zone as a Feature marked "rssiloc": "no-go"."""
    def feature(ring: list[list[float]], props: dict[str, str]) -> dict[str, Any]:
        return {"type": "Feature", "properties": props, "geometry": {"type": "Polygon", "coordinates": [_closed(ring)]}}

    return {"type": "FeatureCollection",
            "features": [feature(fence, {"name": "fence"}), *(feature(z, {"rssiloc": "no-go"}) for z in no_go)]}


def circle_ring(lat: float, lon: float, radius_m: float, n: int = CIRCLE_VERTICES) -> list[list[float]]:
    """A circle about (lat, lon) degrees as n [lon, lat] vertices, counter-clockwise (local equirectangular: the
    fence's extent is at most tens of km)."""
    out = []
    for k in range(n):
        a = 2 * math.pi * k / n
        dlat = math.degrees(radius_m * math.sin(a) / EARTH_RADIUS_M)
        dlon = math.degrees(radius_m * math.cos(a) / (EARTH_RADIUS_M * math.cos(math.radians(lat))))
        out.append([lon + dlon, lat + dlat])
    return out


def from_qgc_plan(plan: Any) -> dict[str, Any]:
    """QGroundControl's .plan (fileType "Plan", geoFence version 2): exactly one inclusion polygon or circle."""
    if not isinstance(plan, dict) or plan.get("fileType") != "Plan":
        raise ValueError("not a QGroundControl plan: no fileType 'Plan'")
    geo = plan.get("geoFence") or {}
    shapes: list[tuple[bool, list[list[float]]]] = []
    for p in geo.get("polygons") or []:
        pts = p.get("polygon") if isinstance(p, dict) else None
        if not isinstance(pts, list) or len(pts) < 3:
            raise ValueError("QGroundControl plan: a fence polygon with fewer than 3 points")
        shapes.append((bool(p.get("inclusion", True)), [[float(q[1]), float(q[0])] for q in pts]))
    for c in geo.get("circles") or []:
        circ = c.get("circle") if isinstance(c, dict) else None
        if not isinstance(circ, dict):
            raise ValueError("QGroundControl plan: a fence circle without its circle")
        (lat, lon), radius = circ["center"], float(circ["radius"])
        shapes.append((bool(c.get("inclusion", True)), circle_ring(float(lat), float(lon), radius)))
    inclusion = [ring for inc, ring in shapes if inc]
    if len(inclusion) != 1:
        raise ValueError(f"QGroundControl plan: {len(inclusion)} inclusion fences; rssiloc flies inside exactly one")
    return _collection(inclusion[0], [ring for inc, ring in shapes if not inc])


def from_mission_planner(text: str, legacy_fen: bool = False) -> dict[str, Any]:
    """Mission Planner's polygon file: "lat lon" per line; a legacy .fen starts with the return point."""
    pts = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        try:
            lat, lon = float(parts[0]), float(parts[1])
        except (IndexError, ValueError):
            raise ValueError(f"polygon file line {n}: expected 'lat lon', got {line[:40]!r}") from None
        pts.append([lon, lat])
    if legacy_fen:
        pts = pts[1:]  # the first point of a .fen is the return point, not a corner
    if len(pts) < 3:
        raise ValueError(f"polygon file: {len(pts)} points, a fence needs 3 or more")
    return _collection(pts, [])


def kml_of_kmz(data: bytes) -> bytes:
    """The KML inside a KMZ: doc.kml, else its first .kml entry."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            names = [n for n in z.namelist() if n.lower().endswith(".kml")]
            if not names:
                raise ValueError("KMZ without a .kml inside")
            name = "doc.kml" if "doc.kml" in names else names[0]
            if z.getinfo(name).file_size > MAX_KMZ_BYTES:
                raise ValueError(f"KMZ: {name} is over {MAX_KMZ_BYTES // (1024 * 1024)} MiB")
            return z.read(name)
    except zipfile.BadZipFile:
        raise ValueError("not a KMZ (zip) file") from None


def _kml_ring(el: ElementTree.Element | None) -> list[list[float]] | None:
    coords = el.find(f".//{KML_NS}coordinates") if el is not None else None
    if coords is None or not (coords.text or "").strip():
        return None
    ring = []
    for tup in coords.text.split():  # type: ignore[union-attr]
        lon, lat, *_alt = tup.split(",")
        ring.append([float(lon), float(lat)])
    return ring


def from_kml(data: bytes) -> dict[str, Any]:
    """A KML document's fence: its first Polygon (outer boundary; inner boundaries no-go), further Polygons whose
    Placemark name or description says "no-go" as no-go zones (others ignored)."""
    try:
        root = ElementTree.fromstring(data)  # the standard library's parser: no entities are expanded
    except ElementTree.ParseError as exc:
        raise ValueError(f"not KML: {exc}") from None
    fence: list[list[float]] | None = None
    no_go: list[list[list[float]]] = []
    for mark in root.iter(f"{KML_NS}Placemark"):
        label = " ".join((mark.findtext(f"{KML_NS}{t}") or "") for t in ("name", "description")).lower()
        for poly in mark.iter(f"{KML_NS}Polygon"):
            outer = _kml_ring(poly.find(f"{KML_NS}outerBoundaryIs"))
            if outer is None:
                continue
            inner = [r for b in poly.findall(f"{KML_NS}innerBoundaryIs") if (r := _kml_ring(b))]
            if fence is None and "no-go" not in label:
                fence = outer
                no_go += inner
            elif "no-go" in label:
                no_go.append(outer)
    if fence is None:
        raise ValueError("KML without a Polygon for the fence")
    return _collection(fence, no_go)



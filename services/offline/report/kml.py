"""KML / KMZ export (OGC KML 2.2: Google Earth, QGroundControl's KML overlay) of a report's GeoJSON
(geojson.feature_collection): one knowledge of what a report draws, two encodings. Each feature is a Placemark named
by its kind (and method), its properties in ExtendedData; points, lines and polygons (the 95% regions) map one to one.
"""

from __future__ import annotations

import io
import zipfile
from typing import Any
from xml.etree import ElementTree as ET

KML_NS = "http://www.opengis.net/kml/2.2"
STYLES = {  # kind -> (line colour aabbggrr, polygon fill aabbggrr): KML writes colours alpha-blue-green-red
    "track": ("ff1e90ff", "00000000"),
    "region95": ("ff0000ff", "400000ff"),
    "estimate": ("ff0000ff", "00000000"),
    "truth": ("ff00c800", "00000000"),
    "fence": ("ff00ffff", "00000000"),
}


def _coords(points: list[list[float]]) -> str:
    return " ".join(f"{p[0]:.7f},{p[1]:.7f}" for p in points)


def _geometry(parent: ET.Element, geom: dict[str, Any]) -> bool:
    kind, c = geom.get("type"), geom.get("coordinates")
    if kind == "Point":
        ET.SubElement(ET.SubElement(parent, "Point"), "coordinates").text = _coords([c])  # type: ignore[list-item]
    elif kind == "LineString":
        ET.SubElement(ET.SubElement(parent, "LineString"), "coordinates").text = _coords(c)  # type: ignore[arg-type]
    elif kind == "Polygon":
        poly = ET.SubElement(parent, "Polygon")
        for i, ring in enumerate(c or []):
            b = ET.SubElement(poly, "outerBoundaryIs" if i == 0 else "innerBoundaryIs")
            ET.SubElement(ET.SubElement(b, "LinearRing"), "coordinates").text = _coords(ring)
    else:
        return False
    return True


def kml_document(fc: dict[str, Any], name: str = "rssiloc report") -> bytes:
    """A KML document (UTF-8 bytes) of a GeoJSON FeatureCollection; features of other geometry types are left out."""
    ET.register_namespace("", KML_NS)
    kml = ET.Element("kml", xmlns=KML_NS)
    doc = ET.SubElement(kml, "Document")
    ET.SubElement(doc, "name").text = name
    for kind, (line, fill) in STYLES.items():
        style = ET.SubElement(doc, "Style", id=kind)
        ET.SubElement(ET.SubElement(style, "LineStyle"), "color").text = line
        ET.SubElement(ET.SubElement(style, "LineStyle"), "width").text = "2"
        ET.SubElement(ET.SubElement(style, "PolyStyle"), "color").text = fill
    for feat in fc.get("features", []):
        props = feat.get("properties") or {}
        mark = ET.Element("Placemark")
        kind = str(props.get("kind", "feature"))
        label = " ".join(str(props[k]) for k in ("kind", "method", "channel") if props.get(k) is not None)
        ET.SubElement(mark, "name").text = label
        if kind in STYLES:
            ET.SubElement(mark, "styleUrl").text = f"#{kind}"
        data = ET.SubElement(mark, "ExtendedData")
        for k, v in props.items():
            d = ET.SubElement(data, "Data", name=str(k))
            ET.SubElement(d, "value").text = "" if v is None else str(v)
        if _geometry(mark, feat.get("geometry") or {}):
            doc.append(mark)
    return bytes(ET.tostring(kml, encoding="utf-8", xml_declaration=True))


def kmz_archive(kml: bytes) -> bytes:
    """A KMZ: the KML as doc.kml in a zip (deflated)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("doc.kml", kml)
    return buf.getvalue()

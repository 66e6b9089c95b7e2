"""The report's files beside its HTML page, each on its flag: GeoJSON (--geojson), KML or KMZ (--kml) and the
ground search as a mission (--mission: a QGroundControl .plan or Mission Planner .waypoints)."""

from __future__ import annotations

import json
from pathlib import Path

from rssiloc.services.offline.report.analysis import Analysis
from rssiloc.services.offline.report.geojson import feature_collection
from rssiloc.services.offline.report.ground_plan import plan_text, search_points
from rssiloc.services.offline.report.kml import kml_document, kmz_archive


def write_exports(analysis: Analysis, source_name: str, geojson: Path | None, kml: Path | None,
                  mission: Path | None) -> None:
    """Write each file asked for (None: not asked); `source_name` titles the KML document."""
    fc = feature_collection(analysis)
    if geojson:
        geojson.write_text(json.dumps(fc, ensure_ascii=False))
    if kml:
        doc = kml_document(fc, f"rssiloc report: {source_name}")
        kml.write_bytes(kmz_archive(doc) if kml.suffix.lower() == ".kmz" else doc)
    if mission:
        finals = [e for v in analysis.channels if (e := v.final(analysis.primary)) is not None]
        regions = {f["properties"]["channel"]: f["geometry"]["coordinates"][0] for f in fc["features"]
                   if f["properties"].get("kind") == "region95" and f["properties"].get("primary")
                   and f["geometry"]["type"] == "Polygon"}
        mission.write_text(plan_text(search_points(finals, regions), mission.suffix.lower()))

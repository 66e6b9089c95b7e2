"""The geofence drawn on the map: the planner's `--fence FILE` (a GeoJSON Polygon or MultiPolygon, or a Feature or
FeatureCollection of them; RFC 7946 [lon, lat]; holes are no-go zones), read and checked once, as one GeoJSON text.

Nothing about it is interpreted beyond being drawable: every ring must have at least 4 positions of finite numbers,
longitude in [-180, 180] and latitude in [-90, 90]; anything else is a ValueError of one line (an argument error).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from rssiloc.services.runtime.foxglove.geojson import collection, feature

MAX_FENCE_BYTES = 10 * 1024 * 1024  # a fence of a few thousand vertices is ~100 kB
FENCE_STYLE = {"color": "#d62728", "weight": 2, "fillOpacity": 0.0, "dashArray": "6 4"}


def _check_ring(ring: Any, where: str) -> None:
    if not isinstance(ring, list) or len(ring) < 4:
        raise ValueError(f"{where}: a ring needs at least 4 positions")
    for pos in ring:
        ok = isinstance(pos, list) and len(pos) >= 2 and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in pos[:2])
        if not ok or not (-180.0 <= pos[0] <= 180.0 and -90.0 <= pos[1] <= 90.0):
            raise ValueError(f"{where}: {json.dumps(pos)[:40]} is not a [lon, lat] position in degrees")


def _polygons(geometry: Any, where: str) -> list[dict[str, Any]]:
    kind = geometry.get("type") if isinstance(geometry, dict) else None
    coords = geometry.get("coordinates") if isinstance(geometry, dict) else None
    if kind == "Polygon" and isinstance(coords, list) and coords:
        for ring in coords:
            _check_ring(ring, where)
        return [{"type": "Polygon", "coordinates": coords}]
    if kind == "MultiPolygon" and isinstance(coords, list) and coords:
        return [p for i, c in enumerate(coords) for p in _polygons({"type": "Polygon", "coordinates": c},
                                                                     f"{where}[{i}]")]
    raise ValueError(f"{where}: a fence is a Polygon or MultiPolygon, not {str(kind)[:40]!r}")


def fence_geojson(path: Path) -> str:
    """The FeatureCollection text of the fence in `path`; ValueError (one line) for a file that is not one."""
    try:
        if path.stat().st_size > MAX_FENCE_BYTES:
            raise ValueError(f"--fence {path}: larger than {MAX_FENCE_BYTES} bytes")
        doc = json.loads(path.read_text(encoding="utf-8-sig"))
    except OSError as exc:
        raise ValueError(f"--fence {path}: cannot read: {exc.strerror}") from None
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(f"--fence {path}: not JSON ({type(exc).__name__})") from None
    kind = doc.get("type") if isinstance(doc, dict) else None
    if kind == "FeatureCollection" and isinstance(doc.get("features"), list):
        geometries = [f.get("geometry") if isinstance(f, dict) else None for f in doc["features"]]
    elif kind == "Feature":
        geometries = [doc.get("geometry")]
    else:
        geometries = [doc]
    polys = [p for i, g in enumerate(geometries) for p in _polygons(g, f"--fence {path}: feature {i}")]
    if not polys:
        raise ValueError(f"--fence {path}: no polygon")
    return collection([feature(p, "fence", FENCE_STYLE) for p in polys])

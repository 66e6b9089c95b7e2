"""Fence files for tests that start ingest with --accept-commands (which needs a fence and an altitude band)."""

from __future__ import annotations

import json
import math
from pathlib import Path

M_PER_DEG_LAT = 111_320.0  # enough for a test box: the fence itself is checked in its own tmerc frame


def box(lat: float, lon: float, half_m: float) -> dict[str, object]:
    """A square GeoJSON Polygon Feature of half-side `half_m` metres about (lat, lon) degrees."""
    dlat = half_m / M_PER_DEG_LAT
    dlon = half_m / (M_PER_DEG_LAT * math.cos(math.radians(lat)))
    ring = [[lon - dlon, lat - dlat], [lon + dlon, lat - dlat], [lon + dlon, lat + dlat], [lon - dlon, lat + dlat],
            [lon - dlon, lat - dlat]]
    return {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [ring]}}


def write_box(path: Path, lat: float, lon: float, half_m: float) -> Path:
    path.write_text(json.dumps(box(lat, lon, half_m)))
    return path


def envelope_flags(fence: Path, alt_min_m: float = 10.0, alt_max_m: float = 120.0) -> list[str]:
    """The flags --accept-commands needs, for this fence and band."""
    return ["--fence", str(fence), "--alt-min-m", f"{alt_min_m:g}", "--alt-max-m", f"{alt_max_m:g}"]

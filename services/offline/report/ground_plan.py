"""The ground search as a ground station's mission: a QGroundControl .plan (fileType Plan, mission version 2, with
the flight's fence as its geoFence when known) or a Mission Planner .waypoints (QGC WPL 110), from a report's final
estimates: per channel a waypoint at the estimate, then its 95% region's boundary (REGION_POINTS points), so a ground
team or a second aircraft can sweep it.
"""

from __future__ import annotations

import json
from typing import Any

from rssiloc.schemas.messages import Estimate

MAV_CMD_NAV_WAYPOINT = 16
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
REGION_POINTS = 8  # points kept of each 95% region's boundary
DEFAULT_ALT_M = 30.0  # above home: a second aircraft's search height; a ground team ignores it


def search_points(estimates: list[Estimate], regions: dict[int, list[list[float]]]) -> list[tuple[float, float]]:
    """(lat, lon) in order: each estimate, then REGION_POINTS points of its region ring [[lon, lat], ...] (by
    channel; none when the region is unknown)."""
    out: list[tuple[float, float]] = []
    for est in estimates:
        out.append((est.lat, est.lon))
        ring = regions.get(est.channel) or []
        if len(ring) > 1:
            pts = ring[:-1] if ring[0] == ring[-1] else ring
            step = max(1, len(pts) // REGION_POINTS)
            out += [(float(p[1]), float(p[0])) for p in pts[::step][:REGION_POINTS]]
    return out


def qgc_plan(points: list[tuple[float, float]], fence_ring_lonlat: list[list[float]] | None = None,
             alt_m: float = DEFAULT_ALT_M) -> dict[str, Any]:
    """A QGroundControl .plan document: simple mission items (NAV_WAYPOINT, relative altitude) through `points`
    and, when given, the fence as its inclusion polygon."""
    items = [{"type": "SimpleItem", "autoContinue": True, "command": MAV_CMD_NAV_WAYPOINT, "doJumpId": k + 1,
              "frame": MAV_FRAME_GLOBAL_RELATIVE_ALT, "params": [0, 0, 0, None, lat, lon, alt_m],
              "Altitude": alt_m, "AltitudeMode": 1, "AMSLAltAboveTerrain": None}
             for k, (lat, lon) in enumerate(points)]
    polygons = []
    if fence_ring_lonlat:
        ring = fence_ring_lonlat[:-1] if fence_ring_lonlat[0] == fence_ring_lonlat[-1] else fence_ring_lonlat
        polygons.append({"inclusion": True, "polygon": [[p[1], p[0]] for p in ring], "version": 1})
    home = [points[0][0], points[0][1], 0.0] if points else [0.0, 0.0, 0.0]
    return {"fileType": "Plan", "groundStation": "rssiloc", "version": 1,
            "mission": {"version": 2, "firmwareType": 3, "vehicleType": 2, "cruiseSpeed": 15, "hoverSpeed": 5,
                        "plannedHomePosition": home, "items": items},
            "geoFence": {"version": 2, "circles": [], "polygons": polygons},
            "rallyPoints": {"version": 2, "points": []}}


def mp_waypoints(points: list[tuple[float, float]], alt_m: float = DEFAULT_ALT_M) -> str:
    """Mission Planner's QGC WPL 110 text: line 0 the home (the first point), then one NAV_WAYPOINT per point."""
    lines = ["QGC WPL 110"]
    if not points:
        return "\n".join(lines) + "\n"
    home = points[0]
    lines.append(f"0\t1\t0\t{MAV_CMD_NAV_WAYPOINT}\t0\t0\t0\t0\t{home[0]:.7f}\t{home[1]:.7f}\t0.000000\t1")
    for k, (lat, lon) in enumerate(points, 1):
        lines.append(f"{k}\t0\t{MAV_FRAME_GLOBAL_RELATIVE_ALT}\t{MAV_CMD_NAV_WAYPOINT}\t0\t0\t0\t0\t{lat:.7f}\t"
                     f"{lon:.7f}\t{alt_m:.6f}\t1")
    return "\n".join(lines) + "\n"


def plan_text(points: list[tuple[float, float]], suffix: str, fence: list[list[float]] | None = None) -> str:
    """The mission file's text by suffix: .plan (QGroundControl) or .waypoints (Mission Planner)."""
    if suffix == ".waypoints":
        return mp_waypoints(points)
    return json.dumps(qgc_plan(points, fence), indent=2)

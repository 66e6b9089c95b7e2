"""A fence as the autopilot's own geofence: MAVLink fence mission items (mission_type MAV_MISSION_TYPE_FENCE), no I/O.

ArduPilot (4.0+) and PX4 take polygon fences as items of MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001; the
allowed area) and ..._EXCLUSION (5002; a no-go zone), one item per vertex, param1 the polygon's vertex count,
x/y the vertex in degE7, frame MAV_FRAME_GLOBAL; a ring is given open (no repeated first vertex). This is a second
layer under ingest's own gate, not a replacement: an autopilot that breaches acts on its own (FENCE_ACTION).
"""

from __future__ import annotations

from dataclasses import dataclass

from rssiloc.services.runtime.geo.fence import Fence

MAV_MISSION_TYPE_FENCE = 1
MAV_FRAME_GLOBAL = 0
INCLUSION, EXCLUSION = 5001, 5002
FENCE_TYPE_POLYGON = 4  # FENCE_TYPE bit (1 max altitude, 2 circle, 4 polygon, 8 min altitude)


@dataclass(frozen=True)
class FenceItem:
    """One vertex: the command (INCLUSION/EXCLUSION), its polygon's vertex count, lat/lon in degE7. (As a mission
    item: param1 = vertices, z = 0, frame MAV_FRAME_GLOBAL.)"""

    command: int
    vertices: int
    lat_e7: int
    lon_e7: int
    z: float = 0.0
    frame: int = MAV_FRAME_GLOBAL


def fence_items(fence: Fence) -> list[FenceItem]:
    """The fence ring as inclusion vertices, then each no-go ring as exclusion vertices, in file order."""
    out: list[FenceItem] = []
    for i, ring in enumerate(fence.rings_lonlat):
        open_ring = ring[:-1]  # the file's ring is closed (last = first); MAVLink's is not
        cmd = INCLUSION if i == 0 else EXCLUSION
        out += [FenceItem(cmd, len(open_ring), round(float(lat) * 1e7), round(float(lon) * 1e7))
                for lon, lat in open_ring]
    return out

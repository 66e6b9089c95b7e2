"""The Foxglove topics rssiloc derives from its messages, in recordings (the recorder) and live (`rssiloc view`).

They start with `/map/` (Foxglove's convention of a leading slash), so they never collide with a Zenoh key (a key
expression cannot start with '/'): the recording readers' key filters never match them, and replay, which publishes
rssiloc keys, leaves them out (a viewer of a replay derives them again from the republished messages).

| topic | schema | from |
|---|---|---|
| `/map/{vehicle}/position` | foxglove.LocationFix | VehiclePosition (covariance type UNKNOWN) |
| `/map/{vehicle}/track` | foxglove.GeoJSON | VehiclePosition: the flight so far, a LineString |
| `/map/{vehicle}/estimate/{channel}/{site}/{method}` | foxglove.LocationFix | Estimate (ENU covariance) |
| `/map/{vehicle}/estimate/{channel}/{site}/{method}/region95` | foxglove.GeoJSON | Estimate: its 95% region |
| `/map/{vehicle}/estimate/{channel}/{site}/{method}/stats` | rssiloc.RegionStats (json) | Estimate: radii to plot |
| `/map/{vehicle}/loiter` | foxglove.GeoJSON | SimTruth: the first-loiter circle |
| `/map/{vehicle}/truth` | foxglove.GeoJSON | SimTruth: the transmitters |
| `/map/{vehicle}/plan` | foxglove.GeoJSON | GuidancePlan: the planner's waypoints |
| `/map/fence` | foxglove.GeoJSON | `--fence FILE` (the planner's geofence) |
"""

from __future__ import annotations

PREFIX = "/map/"


def position(vehicle: str) -> str:
    return f"{PREFIX}{vehicle}/position"


def track(vehicle: str) -> str:
    return f"{PREFIX}{vehicle}/track"


def estimate(vehicle: str, channel: int, site: str, method: str) -> str:
    return f"{PREFIX}{vehicle}/estimate/{channel}/{site}/{method}"


def region95(vehicle: str, channel: int, site: str, method: str) -> str:
    return estimate(vehicle, channel, site, method) + "/region95"


def stats(vehicle: str, channel: int, site: str, method: str) -> str:
    return estimate(vehicle, channel, site, method) + "/stats"


def loiter(vehicle: str) -> str:
    return f"{PREFIX}{vehicle}/loiter"


def truth(vehicle: str) -> str:
    return f"{PREFIX}{vehicle}/truth"


def plan(vehicle: str) -> str:
    return f"{PREFIX}{vehicle}/plan"


FENCE = f"{PREFIX}fence"


def is_map_topic(topic: str) -> bool:
    """A topic of this table (not an rssiloc key)."""
    return topic.startswith(PREFIX)

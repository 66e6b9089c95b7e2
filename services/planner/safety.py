"""The safety gate: what must hold before the planner may publish a guidance command. Pure functions of the data and
its source time (no clock of this computer), so a replay gates exactly as the flight did.

Entry: `guided_reason`, `stale_reason`, `path_reason`, `interval_reason` (None, or why not).
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from rssiloc.schemas.messages import AutopilotState, VehiclePosition, Waypoint
from rssiloc.services.planner import candidates as cand
from rssiloc.services.runtime.airframes import AirframeLimits
from rssiloc.services.runtime.geo.fence import Fence

Array = npt.NDArray[np.float64]
MAX_TURN_CHECK_S = 120  # a fixed-wing's turn-limited track to waypoint 1 is checked this far at most (s at cruise)

NS = 1_000_000_000
# the share of fence_margin_m a fixed-wing's predicted turn-limited track keeps inside: the track models the turn,
# the other half is for what it misses (gtu-sim mixed, 30 seeds: fixes outside 16 at 0, 0 at 0.5 and at 1; the
# planner's paired ratio to the lawnmower 0.84 at 0.5, 0.92 at 1: a wider margin keeps it from the edges)
TRACK_MARGIN_SHARE = 0.5
ALONG_EDGE_SLACK_M = 1.0  # a track along the edge may come this much nearer than the aircraft is: a fix's noise
POSITION_STALE_S = 3.0  # ingest forwards fixes at >= 1 Hz: three missed ones is a lost link or a lost GPS
AUTOPILOT_STALE_S = 3.0  # ArduPilot's HEARTBEAT is 1 Hz: three missed ones and its mode is unknown
# ml publishes every `--every` samples (default 50, at 1 Hz scans 50 s): one late estimate is not an outage, two are
ESTIMATE_STALE_S = 60.0


def loiter_radius_m(wp: Waypoint, airframe: AirframeLimits) -> float:
    """The circle the aircraft flies about `wp`: its own radius, else the airframe's (a fixed-wing always circles;
    a multirotor hovers: 0)."""
    return wp.loiter_radius_m if wp.loiter_radius_m > 0 else airframe.loiter_radius_m


def guided_reason(now_ns: int, autopilot: AutopilotState | None) -> str | None:
    """None when commands may go to the autopilot now; else why not."""
    if autopilot is None:
        return "no autopilot heartbeat yet"
    if now_ns - autopilot.t_ns > AUTOPILOT_STALE_S * NS:
        return f"autopilot heartbeat {(now_ns - autopilot.t_ns) / NS:.1f} s old"
    if not autopilot.guided:
        return f"autopilot in {autopilot.mode}, not GUIDED"
    return None


def stale_reason(now_ns: int, position: VehiclePosition | None, newest_estimate_ns: int | None,
                 first_sample_ns: int | None) -> str | None:
    """None when positions and estimates are fresh at source time `now_ns`; else why not (the plan's reason)."""
    if position is None:
        return "no position yet"
    age = (now_ns - position.t_ns) / NS
    if age > POSITION_STALE_S:
        return f"position {age:.1f} s old"
    since = newest_estimate_ns if newest_estimate_ns is not None else first_sample_ns
    if since is not None and (now_ns - since) / NS > ESTIMATE_STALE_S:
        what = "newest estimate" if newest_estimate_ns is not None else "no estimate since the first sample,"
        return f"{what} {(now_ns - since) / NS:.0f} s old"
    return None


def stopping_point_xy(here_xy: npt.ArrayLike, velocity_en: npt.ArrayLike, airframe: AirframeLimits) -> Array:
    """(2,) m: where an aircraft at here_xy (2,) m moving at velocity_en (2,) m/s (east, north) comes to rest if it
    brakes now, v * response_s + v^2 / (2 brake_mps2) ahead (a multirotor turning onto a new target swings out about
    that far first); here itself for an airframe without brake_mps2."""
    here = np.asarray(here_xy, dtype=float)
    vel = np.asarray(velocity_en, dtype=float)
    speed = float(np.hypot(*vel))
    if airframe.brake_mps2 <= 0.0 or speed < 1e-6:
        return here.copy()
    ahead = speed * airframe.response_s + speed**2 / (2.0 * airframe.brake_mps2)
    return np.asarray(here + vel / speed * ahead, dtype=float)


def tracks_inside(fence: Fence, here_xy: Array, paths_xy: Array, margin_m: float = 0.0) -> npt.NDArray[np.bool_]:
    """(C,) each predicted track (C, K, 2) m from here_xy (2,) m stays inside the fence, margin_m from every edge (or,
    from an aircraft already nearer than that, no nearer than it is, within ALONG_EDGE_SLACK_M). A point at least
    half a step more than the margin from every edge has the whole disc of that radius inside, so both steps through
    it are: tracks whose every point passes that (most) need no segment test; the others (near the edge, where the
    aircraft may fly along it) get the exact test of each segment (5x cheaper than every segment against every edge)."""
    c, k = paths_xy.shape[:2]
    margin = max(0.0, min(margin_m, float(fence.edge_distance_xy(here_xy[None])[0]) - ALONG_EDGE_SLACK_M))
    pts = np.concatenate((np.broadcast_to(here_xy, (c, 1, 2)), paths_xy), axis=1)
    step = float(np.hypot(*np.diff(pts, axis=1).reshape(-1, 2).T).max())
    ok = np.asarray(fence.points_inside_xy(pts.reshape(-1, 2), max(0.5 * step + margin, 1e-6))
                    .reshape(c, k + 1).all(axis=1), dtype=bool)
    near = np.flatnonzero(~ok)
    if near.size:
        seg = fence.segments_inside_xy(pts[near, :-1].reshape(-1, 2), pts[near, 1:].reshape(-1, 2), margin)
        ok[near] = seg.reshape(near.size, k).all(axis=1)
    return ok


def track_margin_m(airframe: AirframeLimits) -> float:
    """How far (m) inside the fence a fixed-wing's predicted turn-limited track must stay."""
    return TRACK_MARGIN_SHARE * airframe.fence_margin_m


def heading_rad(position: VehiclePosition) -> float:
    """The track angle from north, clockwise, radians: the velocity's when moving (> 1 m/s), else the heading."""
    if math.hypot(position.ve_mps, position.vn_mps) > 1.0:
        return math.atan2(position.ve_mps, position.vn_mps)
    return math.radians(position.heading_deg or 0.0)


def nose_rad(position: VehiclePosition, wind_en: tuple[float, float]) -> float:
    """The heading a fixed-wing's rollout in wind_en (m/s) starts from: the nose's (the fix's heading) in a wind,
    else heading_rad (in still air the track is the nose's)."""
    if wind_en != (0.0, 0.0) and position.heading_deg is not None:
        return math.radians(position.heading_deg)
    return heading_rad(position)


def turn_track_xy(here_xy: Array, heading: float, target_xy: Array, airframe: AirframeLimits,
                  wind_en: tuple[float, float] = (0.0, 0.0)) -> Array:
    """(1, K, 2) m: a fixed-wing's turn-limited track (candidates.fixed_wing_paths, at cruise in wind_en m/s, 1 s
    steps) from here to target's loiter circle, long enough to reach it (the distance plus a half turn, at most
    MAX_TURN_CHECK_S)."""
    return cand.fixed_wing_paths((float(here_xy[0]), float(here_xy[1])), heading, target_xy[None, :],
                                 fixed_wing_of(airframe, wind_en), _turn_check_steps(here_xy, target_xy, airframe), 1.0)


def fixed_wing_of(airframe: AirframeLimits, wind_en: tuple[float, float]) -> cand.FixedWing:
    """How the airframe flies to a guided point (candidates.FixedWing) at cruise in the wind wind_en (m/s)."""
    return cand.FixedWing(airframe.cruise_mps, airframe.min_turn_radius_m, airframe.loiter_radius_m, wind_en=wind_en,
                          response_s=airframe.response_s)


def _turn_check_steps(here_xy: Array, target_xy: Array, airframe: AirframeLimits) -> int:
    dist = float(np.hypot(*(target_xy - here_xy)))
    return int(min(math.ceil((dist + math.pi * airframe.min_turn_radius_m) / airframe.cruise_mps) + 1,
                   MAX_TURN_CHECK_S))


def turn_tracks_inside(fence: Fence, here_xy: Array, heading: float, targets: Array, paths_xy: Array,
                       wing: cand.FixedWing, interval_s: float, margin_m: float) -> npt.NDArray[np.bool_]:
    """(C,) a fixed-wing's predicted tracks paths_xy (C, K, 2) m to each target (C, 2) (candidates.fixed_wing_paths
    from here_xy on heading, as `wing` flies, a reading every interval_s) stay margin_m inside (tracks_inside), and so
    do the same target's tracks turning right and turning left where the turn starts so far off the course that the
    autopilot may take it either way (candidates.ambiguous_turns); such a turn onto a circle the aircraft is already
    near is refused outright (candidates.reversal_near: the autopilot's S-turn is not predicted)."""
    ok = tracks_inside(fence, here_xy, paths_xy, margin_m)
    h = (float(here_xy[0]), float(here_xy[1]))
    ok &= ~cand.reversal_near(h, heading, targets, wing)
    both = np.flatnonzero(ok)
    both = both[cand.ambiguous_turns(h, heading, targets[both], wing)]
    for turn in (1.0, -1.0):
        if both.size:
            other = cand.fixed_wing_paths(h, heading, targets[both], wing, paths_xy.shape[1], interval_s, turn)
            ok[both] = tracks_inside(fence, here_xy, other, margin_m)
            both = both[ok[both]]
    return ok


def path_reason(position: VehiclePosition, waypoints: Sequence[Waypoint], fence: Fence, alt_min_m: float,
                alt_max_m: float, airframe: AirframeLimits, wind_en: tuple[float, float] = (0.0, 0.0)) -> str | None:
    """None when the whole path may be flown: from the aircraft's position through each waypoint in turn, every
    waypoint in [alt_min_m, alt_max_m] above home, every straight leg and every loiter circle inside the fence by
    airframe.fence_margin_m, a fixed-wing's turn-limited track by track_margin_m both in still air and in the wind
    wind_en (east, north m/s: wind.py); else the first reason it may not (the plan's reason)."""
    if not waypoints:
        return "no waypoint"
    margin = airframe.fence_margin_m
    for i, wp in enumerate(waypoints):
        if not alt_min_m <= wp.rel_alt_m <= alt_max_m:
            return f"waypoint {i + 1} at {wp.rel_alt_m:.1f} m, outside the altitude band {alt_min_m:g}-{alt_max_m:g} m"
    if not fence.contains_point(position.lat, position.lon):
        return "the aircraft is outside the fence"
    for i, wp in enumerate(waypoints):
        if not fence.contains_point(wp.lat, wp.lon, margin):
            return f"waypoint {i + 1} outside the fence (margin {margin:g} m)"
    # the leg from the aircraft may start inside the margin (it may be flying along the edge): only the fence itself
    points = [(position.lat, position.lon)] + [(wp.lat, wp.lon) for wp in waypoints]
    if not fence.contains_path(points[:2], 0.0):
        return "the path to waypoint 1 leaves the fence"
    if airframe.brake_mps2 > 0.0:  # the turn onto the new target: out to the stopping point, then to waypoint 1
        here = fence.to_local(position.lat, position.lon)
        stop = stopping_point_xy(here[0], (position.ve_mps, position.vn_mps), airframe)[None, :]
        wp1 = fence.to_local(waypoints[0].lat, waypoints[0].lon)
        if not bool(fence.segments_inside_xy(here, stop, 0.0)[0]):
            return (f"at {math.hypot(position.ve_mps, position.vn_mps):.1f} m/s its stopping point is outside "
                    "the fence: no turn now")
        if not bool(fence.segments_inside_xy(stop, wp1, 0.0)[0]):
            return "the turn to waypoint 1 from its stopping point leaves the fence"
    for i in range(1, len(points) - 1):
        if not fence.contains_path(points[i:i + 2], margin):
            return f"the path from waypoint {i} to {i + 1} leaves the fence (margin {margin:g} m)"
    for i, wp in enumerate(waypoints):
        radius = loiter_radius_m(wp, airframe)
        if radius <= 0:
            continue
        if airframe.min_turn_radius_m > 0 and radius < airframe.min_turn_radius_m:
            return (f"waypoint {i + 1}: loiter radius {radius:.0f} m is tighter than the {airframe.name}'s "
                    f"{airframe.min_turn_radius_m:.0f} m turn")
        if not fence.contains_circle(wp.lat, wp.lon, radius, margin):
            return f"waypoint {i + 1}: its {radius:.0f} m loiter circle leaves the fence (margin {margin:g} m)"
    if airframe.min_turn_radius_m > 0.0:  # last, the costliest: a fixed-wing flies its turn-limited track instead
        here = fence.to_local(position.lat, position.lon)[0]
        wp1 = fence.to_local(waypoints[0].lat, waypoints[0].lon)[0]
        # track_margin_m inside: the autopilot's guidance turns wider than the model (gtu-sim mixed, at margin 0:
        # 16-103 fixes outside). In still air and in the estimated wind: a wrong estimate (a headwind overstated on a
        # straight leg tightens the predicted upwind turn) never passes what still air refuses
        for wind in dict.fromkeys(((0.0, 0.0), wind_en)):
            nose = nose_rad(position, wind)
            wing = fixed_wing_of(airframe, wind)
            if bool(cand.reversal_near((float(here[0]), float(here[1])), nose, wp1[None, :], wing)[0]):
                return (f"waypoint 1 is {math.dist(here, wp1):.0f} m away, its loiter circle flown against the "
                        "aircraft's course: a reversal there is an S-turn the model does not predict")
            track = turn_track_xy(here, nose, wp1, airframe, wind)
            if not bool(turn_tracks_inside(fence, here, nose, wp1[None, :], track, wing, 1.0,
                                           track_margin_m(airframe))[0]):
                return "the turn-limited track to waypoint 1 leaves the fence" + (
                    f" in the {math.hypot(*wind):.1f} m/s wind" if wind != (0.0, 0.0) else "")
    return None


def interval_reason(now_ns: int, last_command_ns: int | None, min_interval_s: float) -> str | None:
    """None when a command may go now; else how long the interval still holds it."""
    if last_command_ns is None:
        return None
    left = min_interval_s - (now_ns - last_command_ns) / NS
    return f"next command in {left:.1f} s" if left > 0 else None

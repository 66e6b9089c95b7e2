"""The coverage strategy (`rssiloc planner --strategy survey`): the survey's coverage first, flown faster and coarse
to fine, then new ground about the estimate; never an orbit.

Entry: `choose(state, now_ns)` (pure). Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from rssiloc.schemas.messages import Estimate
from rssiloc.services.planner import strategy as info
from rssiloc.services.planner.search_state import Decision, SearchState

Array = npt.NDArray[np.float64]
LANE_SPACING_M = 30.0  # the lawnmower's line spacing (afar's survey: AFAR_LINE_SPACING_M)
PASS_SPACING_M = 2 * LANE_SPACING_M  # each of the first two passes: every other lawnmower line
LOCAL_SPACING_M = 20.0  # the local passes' lanes, m apart
LOCAL_SIDE_FACTOR = 3.0  # a local pass covers a square of this x the 95% radius ...
LOCAL_SIDE_M = (80.0, 200.0)  # ... clamped to this, m
INSET_M = 15.0  # lanes this far inside the fence's box (the lawnmower's AFAR_INSET_M; the gate's margin is less)
REACH_M = {True: 12.0, False: 60.0}  # a lane end is reached within this (multirotor / fixed-wing, whose turn is wide)
SAMPLE_STEP_M = 5.0  # lanes are clipped to the fence at this resolution
COVERED_M = 8.0  # a lane's point is covered by a reading this close (less than half the local spacing)
OPEN_SHARE = 0.5  # a local lane less covered than this is still to fly
FLOWN_SHARE = 0.9  # ... and one being flown is finished once this much of it is covered
ALONG_COS = 0.8  # flying along a lane: the velocity within ~37 degrees of it


def lanes(box: tuple[float, float, float, float], spacing_m: float, offset_m: float, vertical: bool
          ) -> list[tuple[float, float, float, float]]:
    """Boustrophedon lanes over box (x0, y0, x1, y1) m: (xa, ya, xb, yb) in flying order, spacing_m apart starting
    offset_m in from the box's low edge; east-west lanes stacked north (vertical=False) or north-south stacked east."""
    x0, y0, x1, y1 = box
    lo, hi = (x0, x1) if vertical else (y0, y1)
    a, b = (y0, y1) if vertical else (x0, x1)
    out = []
    for k, c in enumerate(np.arange(lo + offset_m, hi + 1e-6, spacing_m)):
        s, e = (a, b) if k % 2 == 0 else (b, a)
        out.append((float(c), s, float(c), e) if vertical else (s, float(c), e, float(c)))
    return out


def clipped(state: SearchState, lane: tuple[float, float, float, float]) -> tuple[Array, Array] | None:
    """The lane's part inside the fence by the airframe's margin (first and last inside point), None if none."""
    xa, ya, xb, yb = lane
    n = max(2, math.ceil(math.hypot(xb - xa, yb - ya) / SAMPLE_STEP_M) + 1)
    pts = np.column_stack([np.linspace(xa, xb, n), np.linspace(ya, yb, n)])
    inside = np.flatnonzero(state.fence.points_inside_xy(pts, max(state.airframe.fence_margin_m, info.EDGE_MARGIN_M)))
    if inside.size < 2:
        return None
    return pts[inside[0]], pts[inside[-1]]


def pass_points(state: SearchState, box: tuple[float, float, float, float], spacing_m: float, offset_m: float,
                vertical: bool) -> Array:
    """The ends of a pass's lanes in flying order, (K, 2) m."""
    ends = [p for lane in lanes(box, spacing_m, offset_m, vertical) if (c := clipped(state, lane)) for p in c]
    return np.array(ends, dtype=float).reshape(-1, 2)


def progress(points: Array, past: Array, start: int, reach_m: float) -> tuple[int, int]:
    """How far a pass has been flown: (the index of its first end not yet reached, the reading index after which
    it counts), reading the track `past` (N, 2) m from reading `start` on."""
    j = start
    for i, p in enumerate(points):
        d = np.hypot(past[j:, 0] - p[0], past[j:, 1] - p[1])
        hit = np.flatnonzero(d <= reach_m)
        if hit.size == 0:
            return i, j
        j += int(hit[0]) + 1
    return len(points), j


def widest(state: SearchState) -> Estimate | None:
    """The newest usable estimate of the unfound channel whose 95% region is widest (found ones when all are)."""
    ests = ([ch.estimate for c, ch in sorted(state.channels.items()) if c not in state.found
             and info._usable(ch.estimate)]
            or [ch.estimate for ch in state.channels.values() if info._usable(ch.estimate)])
    usable = [e for e in ests if e is not None]
    return max(usable, key=lambda e: e.radius95_m or math.inf) if usable else None


def choose(state: SearchState, now_ns: int) -> Decision:
    """The next lane end to fly to (module docstring). Deterministic."""
    if state.time_left_s <= 0.0:
        return Decision([], None, reason="time budget used")
    if state.channels and all(c in state.found for c in state.channels) and not state.refine:
        return Decision([], None, reason="every channel heard is found")
    alt = float(min(max(state.alt_m, state.alt_min_m), state.alt_max_m))
    ring = state.fence.rings_xy[0]
    box = (float(ring[:, 0].min()) + INSET_M, float(ring[:, 1].min()) + INSET_M,
           float(ring[:, 0].max()) - INSET_M, float(ring[:, 1].max()) - INSET_M)
    here = state.fence.to_local(state.position.lat, state.position.lon)[0]
    past = info.past_positions(state)
    track = np.vstack([past, here[None, :]]) if past is not None else here[None, :]
    reach = REACH_M[state.airframe.hovers]
    j = 0
    for p, offset in enumerate((0.0, 0.5 * PASS_SPACING_M)):
        pts = pass_points(state, box, PASS_SPACING_M, offset, vertical=False)
        pts = pts if p == 0 else pts[::-1]  # the second pass back from where the first ended
        i, j = progress(pts, track, j, reach)
        if i < len(pts):
            return _go(state, here, pts[i:], alt, f"survey pass {p + 1}: lane end {i + 1} of {len(pts)}")
    est = widest(state)
    if est is None:
        return Decision([], None, reason="survey flown: no estimate to refine about")
    return _local(state, here, track, box, est, alt)


def lane_coverage(ends: list[tuple[Array, Array]], tree: cKDTree) -> Array:
    """(L,) the share of each lane (a, b) m whose points lie within COVERED_M of a reading."""
    out = np.empty(len(ends))
    for k, (a, b) in enumerate(ends):
        n = max(2, math.ceil(float(np.hypot(*(b - a))) / SAMPLE_STEP_M) + 1)
        pts = np.column_stack([np.linspace(a[0], b[0], n), np.linspace(a[1], b[1], n)])
        d, _ = tree.query(pts, distance_upper_bound=COVERED_M)
        out[k] = float(np.mean(np.isfinite(d)))
    return out


def _local(state: SearchState, here: Array, track: Array, box: tuple[float, float, float, float], est: Estimate,
           alt: float) -> Decision:
    """Pass 3 on: the lanes (both orientations) of a square about the estimate; finish the lane being flown, else
    fly the nearest lane not yet covered, from its nearer end."""
    centre = state.fence.to_local(est.lat, est.lon)[0]
    half = 0.5 * float(np.clip(LOCAL_SIDE_FACTOR * (est.radius95_m or LOCAL_SIDE_M[1]), *LOCAL_SIDE_M))
    local = (max(box[0], centre[0] - half), max(box[1], centre[1] - half),
             min(box[2], centre[0] + half), min(box[3], centre[1] + half))
    ends = [c for v in (False, True) for lane in lanes(local, LOCAL_SPACING_M, 0.5 * LOCAL_SPACING_M, v)
            if (c := clipped(state, lane))]
    if not ends:
        return Decision([], est.channel, reason="no local lane inside the fence")
    cover = lane_coverage(ends, cKDTree(track))
    vel = np.array([state.position.ve_mps, state.position.vn_mps])
    speed = float(np.hypot(*vel))
    for k, (a, b) in enumerate(ends):  # the lane being flown: on it, along it, not yet covered
        ab = b - a
        length = float(np.hypot(*ab))
        t = float(np.clip(np.dot(here - a, ab) / max(length**2, 1e-9), 0.0, 1.0))
        along = abs(float(np.dot(vel, ab))) / max(speed * length, 1e-9)
        if float(np.hypot(*(a + t * ab - here))) < REACH_M[True] and speed > 1.0 and along > ALONG_COS \
                and cover[k] < FLOWN_SHARE:
            ahead = b if float(np.dot(vel, ab)) > 0 else a
            return _go(state, here, ahead[None, :], alt, f"local lanes about channel {est.channel}: along lane "
                                                         f"{k + 1} of {len(ends)}", est.channel)
    open_lanes = [k for k in range(len(ends)) if cover[k] < OPEN_SHARE]
    if not open_lanes:
        d = info.choose(state, 0)
        return Decision(d.waypoints, d.channel, d.predicted_radius95_m, d.information_gain,
                        f"local lanes covered: {d.reason}"[:256], d.speed_mps, d.extra)
    dist = [min(float(np.hypot(*(ends[k][0] - here))), float(np.hypot(*(ends[k][1] - here)))) for k in open_lanes]
    k = open_lanes[int(np.argmin(dist))]
    a, b = ends[k]
    near, far = (a, b) if np.hypot(*(a - here)) <= np.hypot(*(b - here)) else (b, a)
    legs = np.array([far]) if float(np.hypot(*(near - here))) < REACH_M[True] else np.array([near, far])
    return _go(state, here, legs, alt, f"local lanes about channel {est.channel}: to lane {k + 1} "
                                                        f"of {len(ends)} ({cover[k]:.0%} covered)", est.channel)


def _go(state: SearchState, here: Array, ends: Array, alt: float, reason: str, channel: int | None = None
        ) -> Decision:
    """Fly to the first of `ends` (the next lane end) if its leg may be flown; else say so (the gate decides)."""
    target = ends[0]
    if not bool(info._legs_ok(state, here, target[None, :])[0]) and state.airframe.hovers:
        reason += " (its leg is refused here: holding course)"
    wps = [info._waypoint(state, p, alt) for p in ends[:2]]
    return Decision(wps, channel if channel is not None else (min(state.channels) if state.channels else None),
                    reason=reason, speed_mps=info._speed(state), extra={"coverage": 1.0})

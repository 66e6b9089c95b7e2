"""Candidate paths for the planner: where the aircraft would be at each of its next readings if it were commanded to
a given point now, under the airframe's limits. Pure numpy, batched over candidates; local east/north metres.

A guided command is one point (ArduPilot's guided waypoint): a multirotor flies straight to it and hovers; a
fixed-wing turns toward it at no less than its minimum turn radius and then loiters about it at its loiter radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
SUB_STEPS = 4  # kinematic sub-steps per reading interval for the fixed-wing rollout (heading rate limit)
# a target further off the course than this may be turned to either way: the autopilot's guidance decides, not the
# model (gtu-sim outside seed 7: the model turned left toward the circle's centre 161 deg off, the simulator's L1
# pursuit of a point on the circle turned right, and out of the fence; ArduPlane's loiter capture aims at the centre)
AMBIGUOUS_TURN_RAD = math.radians(120.0)


def target_points(centres: list[tuple[float, float, float]], area_xy: Array | None, here: tuple[float, float],
                  n_angles: int = 16, grid: int = 7) -> Array:
    """Target points (P, 2) m: rings about each (x, y, scale m) centre at 0.35, 0.7, 1.4 and 2.8 scales plus the
    centre itself (paths through and about the estimate), a grid x grid lattice over the area's bounding box
    (area_xy (V, 2), None: none) and points 60 and 150 m out from `here` in every direction (a cheap move now)."""
    ang = np.arange(n_angles) * (2.0 * math.pi / n_angles)
    ring = np.stack((np.cos(ang), np.sin(ang)), axis=-1)  # (A, 2)
    pts: list[Array] = []
    for cx, cy, scale in centres:
        pts.append(np.array([[cx, cy]]))
        for f in (0.35, 0.7, 1.4, 2.8):
            pts.append(np.array([cx, cy]) + f * scale * ring)
    if area_xy is not None and len(area_xy):
        lo, hi = area_xy.min(axis=0), area_xy.max(axis=0)
        u = (np.arange(grid) + 0.5) / grid
        gx, gy = np.meshgrid(lo[0] + u * (hi[0] - lo[0]), lo[1] + u * (hi[1] - lo[1]))
        pts.append(np.stack((gx.ravel(), gy.ravel()), axis=-1))
    for r in (60.0, 150.0):
        pts.append(np.asarray(here) + r * ring[::2])
    return np.concatenate(pts, axis=0)


def multirotor_paths(here: tuple[float, float], targets: Array, speed_mps: float, k: int,
                     interval_s: float = 1.0) -> tuple[Array, Array]:
    """Straight flights at speed_mps from `here` to each target (C, 2), then a hover: the positions (C, k, 2) m at
    the next k readings (one per interval_s) and each path's flying time (C,) s, capped at k * interval_s (the
    hover's readings repeat one place: they share one shadowing value and add nothing once whitened)."""
    d = targets - np.asarray(here)[None, :]
    dist = np.hypot(d[:, 0], d[:, 1])
    u = d / np.maximum(dist, 1e-9)[:, None]
    s = np.minimum(speed_mps * interval_s * np.arange(1, k + 1)[None, :], dist[:, None])  # (C, k) m along
    pos = np.asarray(here)[None, None, :] + s[..., None] * u[:, None, :]
    return pos, np.minimum(dist / max(speed_mps, 1e-9), k * interval_s)


@dataclass(frozen=True)
class FixedWing:
    """How a fixed-wing flies to a guided point: at speed_mps (m/s), turning no tighter than min_turn_radius_m (m),
    then loitering about the point at loiter_radius_m (m), clockwise seen from above unless `clockwise` is False, in
    a wind wind_en (east, north) m/s that carries it (planner/wind.py estimates it), flying on straight for
    response_s (s) before it turns (a roll reversal: AirframeLimits.response_s)."""

    speed_mps: float
    min_turn_radius_m: float
    loiter_radius_m: float
    clockwise: bool = True
    wind_en: tuple[float, float] = (0.0, 0.0)
    response_s: float = 0.0


def _steer(px: Array, py: Array, targets: Array, r_l: float, sign: float) -> Array:
    """(C,) the ground track (rad from north, clockwise) a fixed-wing at (px, py) (C,) m steers for each target's
    loiter circle of radius r_l m: straight at it from beyond twice the radius, else the circle's tangent (clockwise
    seen from above for sign = +1) plus a correction toward the circle."""
    rx, ry = px - targets[:, 0], py - targets[:, 1]
    d = np.maximum(np.hypot(rx, ry), 1e-9)
    ux, uy = rx / d, ry / d  # outward unit vector
    tx, ty = sign * uy, -sign * ux
    corr = np.clip((d - r_l) / r_l, -1.0, 1.0) * 2.0
    far = d > 2.0 * r_l
    return np.asarray(np.arctan2(np.where(far, -ux, tx - corr * ux), np.where(far, -uy, ty - corr * uy)), dtype=float)


def _course(psi: Array, wing: FixedWing) -> Array:
    """(C,) the ground track (rad) of a nose on psi (C,) rad at the wing's airspeed in its wind."""
    we, wn = wing.wind_en
    return np.asarray(np.arctan2(wing.speed_mps * np.sin(psi) + we, wing.speed_mps * np.cos(psi) + wn), dtype=float)


def _wrap(a: Array) -> Array:
    return np.asarray((a + math.pi) % (2.0 * math.pi) - math.pi, dtype=float)


def ambiguous_turns(here: tuple[float, float], heading_rad: float, targets: Array, wing: FixedWing
                    ) -> npt.NDArray[np.bool_]:
    """(C,) the turn toward each target (C, 2) m starts more than AMBIGUOUS_TURN_RAD off the course: the autopilot
    may take it either way (fixed_wing_paths' `turn`)."""
    r_l = max(wing.loiter_radius_m, wing.min_turn_radius_m)
    c = targets.shape[0]
    want = _steer(np.full(c, float(here[0])), np.full(c, float(here[1])), targets, r_l,
                  1.0 if wing.clockwise else -1.0)
    return np.asarray(np.abs(_wrap(want - _course(np.full(c, float(heading_rad)), wing))) > AMBIGUOUS_TURN_RAD)


def reversal_near(here: tuple[float, float], heading_rad: float, targets: Array, wing: FixedWing
                  ) -> npt.NDArray[np.bool_]:
    """(C,) the turn toward each target (C, 2) m is ambiguous (ambiguous_turns) while the aircraft is within twice
    the loiter radius of it: on or near the circle, flying against its direction. There an L1 pursuit of a point
    ahead on the circle passes behind the aircraft mid-turn and flips its bank, an S-turn wider than either turn
    alone (gtu-sim outside seed 27: a point 55 m away, the plane turned left 4 s, then right, 77 m past the edge)."""
    r_l = max(wing.loiter_radius_m, wing.min_turn_radius_m)
    near = np.hypot(targets[:, 0] - here[0], targets[:, 1] - here[1]) < 2.0 * r_l
    return np.asarray(near & ambiguous_turns(here, heading_rad, targets, wing))


def fixed_wing_paths(here: tuple[float, float], heading_rad: float, targets: Array, wing: FixedWing, k: int,
                     interval_s: float = 1.0, turn: float = 0.0) -> Array:
    """The positions (C, k, 2) m at the next k readings of a fixed-wing flying as `wing` says from `here` on
    heading_rad (from north, clockwise) commanded to each target (C, 2): it turns toward the target at a heading rate
    no more than speed / min_turn_radius_m, and within twice the loiter radius steers onto the loiter circle about it
    (the tangent plus a correction toward the circle), as a guided waypoint is flown. heading_rad is the nose's: in
    wing.wind_en the ground track (air velocity plus wind) is what is steered, and the turn widens downwind. `turn`
    +1 (right) or -1 (left): while the steering direction is more than AMBIGUOUS_TURN_RAD off the course, the turn
    goes that way (0: always the shorter way)."""
    speed_mps = wing.speed_mps
    we, wn = wing.wind_en
    c = targets.shape[0]
    dt = interval_s / SUB_STEPS
    rate = speed_mps / max(wing.min_turn_radius_m, 1e-6) * dt  # rad per sub-step
    px = np.full(c, float(here[0]))
    py = np.full(c, float(here[1]))
    psi = np.full(c, float(heading_rad))
    r_l = max(wing.loiter_radius_m, wing.min_turn_radius_m)
    sign = 1.0 if wing.clockwise else -1.0
    out = np.empty((c, k, 2))
    for i in range(k * SUB_STEPS):
        err = _wrap(_steer(px, py, targets, r_l, sign) - _course(psi, wing))  # _course is psi itself in still air
        if turn:
            err = np.where(np.abs(err) > AMBIGUOUS_TURN_RAD, turn * np.abs(err), err)
        if (i + 1) * dt > wing.response_s:
            psi = psi + np.clip(err, -rate, rate)
        px = px + (speed_mps * np.sin(psi) + we) * dt
        py = py + (speed_mps * np.cos(psi) + wn) * dt
        if (i + 1) % SUB_STEPS == 0:
            j = (i + 1) // SUB_STEPS - 1
            out[:, j, 0], out[:, j, 1] = px, py
    return out


def loiter_circle(centre: tuple[float, float], radius_m: float, n: int = 16) -> Array:
    """(n, 2) m points on the circle of radius_m about centre (the whole circle a fixed-wing loiter flies)."""
    a = np.arange(n + 1) * (2.0 * math.pi / n)
    return np.stack((centre[0] + radius_m * np.cos(a), centre[1] + radius_m * np.sin(a)), axis=-1)

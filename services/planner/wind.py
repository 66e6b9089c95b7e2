"""The wind a fixed-wing flies in, estimated from its own fixes: ground velocity = airspeed x nose direction + wind.

Over a window of fixes with the nose's heading (GLOBAL_POSITION_INT.hdg: the yaw, not the track) the airspeed A
and the wind (we, wn) are the least-squares solution of ve = A sin(yaw) + we, vn = A cos(yaw) + wn. A turn makes the
three separable; on a straight leg A and the along-track wind are not, so a weak prior holds A near cruise.
Pure: the estimate is a function of the fixes the planner saw, so a replay estimates the same wind.

Entry: `fit_wind(ve, vn, yaw, cruise)`; `WindEstimate` keeps the window.
Measured on gtu-sim seed 27's own mission (3 m/s steady wind, 0.8 m/s gusts; tests/unit/test_wind.py): while the
aircraft turns, the estimate is within 0.3-0.9 m/s of the steady wind (median per minute).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import numpy.typing as npt

from rssiloc.schemas.messages import VehiclePosition

Array = npt.NDArray[np.float64]
NS = 1_000_000_000
WINDOW_S = 30.0  # fixes this old or newer: long enough for most of a turn, short enough to follow a change
MIN_FIXES = 10  # fewer and the wind is taken as still air
PRIOR_FIXES = 5.0  # the airspeed prior (A = cruise) weighs as much as this many fixes
MIN_GROUND_MPS = 5.0  # slower fixes (on the ground, taking off) say nothing of the air
# faster fixes are no small UAV's (a corrupt velocity: one finite 1e300 m/s fix held the wind at its cap for 30 s)
MAX_GROUND_MPS = 150.0
MAX_WIND_FRACTION = 0.6  # of cruise: a stronger estimate is clipped to this (beyond it the model's pursuit fails)


def fit_wind(ve: Array, vn: Array, yaw: Array, cruise_mps: float) -> tuple[float, float, float]:
    """(we, wn, airspeed) m/s from fixes' ground velocity ve, vn (N,) m/s and nose heading yaw (N,) rad from north,
    clockwise; the airspeed held near cruise_mps by a prior worth PRIOR_FIXES fixes."""
    n = int(ve.size)
    m = np.zeros((2 * n + 1, 3))
    y = np.zeros(2 * n + 1)
    m[:n, 0], m[:n, 1], y[:n] = np.sin(yaw), 1.0, ve
    m[n:2 * n, 0], m[n:2 * n, 2], y[n:2 * n] = np.cos(yaw), 1.0, vn
    lam = math.sqrt(PRIOR_FIXES)
    m[-1, 0], y[-1] = lam, lam * cruise_mps
    sol = np.linalg.lstsq(m, y, rcond=None)[0]
    return float(sol[1]), float(sol[2]), float(sol[0])


class WindEstimate:
    """The window of fixes (source time) and the wind they give. `add` each new fix; `wind_en` the estimate."""

    def __init__(self, window_s: float = WINDOW_S) -> None:
        self.window_ns = int(window_s * NS)
        self._fixes: deque[tuple[int, float, float, float]] = deque()
        self.implausible = 0  # fixes left out for a ground speed above MAX_GROUND_MPS

    def add(self, position: VehiclePosition) -> None:
        """Keep a fix that carries a heading and moves at a plausible speed; drop those older than the window
        behind it."""
        if self._fixes and position.t_ns <= self._fixes[-1][0]:
            return  # the same fix again (a planning step without a new one), or one out of order
        ground = math.hypot(position.ve_mps, position.vn_mps)
        if ground > MAX_GROUND_MPS:
            self.implausible += 1
            return
        if position.heading_deg is None or ground < MIN_GROUND_MPS:
            return
        self._fixes.append((position.t_ns, position.ve_mps, position.vn_mps, math.radians(position.heading_deg)))
        while self._fixes and self._fixes[0][0] < position.t_ns - self.window_ns:
            self._fixes.popleft()

    def wind_en(self, cruise_mps: float) -> tuple[float, float]:
        """(east, north) m/s the air moves: still air with fewer than MIN_FIXES fixes; at most MAX_WIND_FRACTION x
        cruise_mps in magnitude."""
        if len(self._fixes) < MIN_FIXES:
            return (0.0, 0.0)
        a = np.asarray(self._fixes, dtype=float)
        we, wn, _air = fit_wind(a[:, 1], a[:, 2], a[:, 3], cruise_mps)
        speed = math.hypot(we, wn)
        cap = MAX_WIND_FRACTION * cruise_mps
        if speed > cap:
            we, wn = we * cap / speed, wn * cap / speed
        return (we, wn)

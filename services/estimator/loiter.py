"""Detect the first loiter of a track: a steady turn in one direction at a stable radius, for at least one circle."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class LoiterParams:
    """min_turns: full circles needed; min_turn_rate_dps: slower heading change counts as straight (a 150 m loiter
    at 20 m/s turns ~7.6 deg/s; GPS jitter on a straight leg is well below 1.5); max_gap: samples of the wrong or no
    turn tolerated inside a loiter (GPS jitter); max_radius_cv: std/mean of the radius about the fitted centre;
    radius bounds in metres; min_step_m: displacements shorter than this give no heading (standing still);
    require_exit: a loiter counts only once the aircraft has left it (so the fit sees all its turns)."""

    min_turns: float = 1.0
    min_turn_rate_dps: float = 1.5
    max_gap: int = 2
    max_radius_cv: float = 0.25
    min_radius_m: float = 20.0
    max_radius_m: float = 3000.0
    min_step_m: float = 1.0
    require_exit: bool = True


@dataclass(frozen=True)
class Loiter:
    """Samples [start, end) of the track form the loiter; centre (cx, cy) and radius in the track's frame, metres;
    direction +1 counter-clockwise, -1 clockwise; turns = total heading change / 360 deg."""

    start: int
    end: int
    cx: float
    cy: float
    radius_m: float
    radius_cv: float
    direction: int
    turns: float


def fit_circle(x: Array, y: Array) -> tuple[float, float, float]:
    """Algebraic (Kasa) circle fit of points x, y (N,) metres -> centre x, centre y, radius."""
    cx0, cy0 = float(x.mean()), float(y.mean())
    u, v = x - cx0, y - cy0
    a = np.column_stack((2 * u, 2 * v, np.ones_like(u)))
    sol, *_ = np.linalg.lstsq(a, u * u + v * v, rcond=None)
    r2 = sol[2] + sol[0] ** 2 + sol[1] ** 2
    return float(sol[0] + cx0), float(sol[1] + cy0), float(np.sqrt(max(r2, 0.0)))


def detect_first_loiter(t_s: Array, x_m: Array, y_m: Array, params: LoiterParams | None = None) -> Loiter | None:
    """The first loiter in a track of positions x, y (N,) metres at times t_s (N,) seconds, or None.

    Heading changes between consecutive displacements are signed turns; a loiter is a run of turns of one sign above
    the rate threshold (with at most max_gap other samples inside) whose total reaches min_turns circles and whose
    points lie on a circle of stable radius. The run is taken as far as it goes in the data given.
    """
    p = params or LoiterParams()
    if x_m.size < 8:
        return None
    dx, dy = np.diff(x_m), np.diff(y_m)
    moving = np.hypot(dx, dy) >= p.min_step_m
    idx = np.flatnonzero(moving)  # displacement k goes from sample k to k+1
    if idx.size < 4:
        return None
    heading = np.arctan2(dy[idx], dx[idx])
    dpsi = (np.diff(heading) + np.pi) % (2 * np.pi) - np.pi
    dt = np.maximum(np.diff(t_s[idx]), 1e-3)
    rate = np.degrees(dpsi) / dt
    sign = np.where(rate > p.min_turn_rate_dps, 1, np.where(rate < -p.min_turn_rate_dps, -1, 0))
    need = 2 * np.pi * p.min_turns
    i = 0
    while i < sign.size:
        if sign[i] == 0:
            i += 1
            continue
        s = int(sign[i])
        j, gap, total, last_good = i, 0, 0.0, i
        while j < sign.size:
            if sign[j] == s:
                gap = 0
                last_good = j
            else:
                gap += 1
                if gap > p.max_gap:
                    break
            total += float(dpsi[j]) * s
            j += 1
        turn_total = float(np.sum(dpsi[i : last_good + 1]) * s)
        if p.require_exit and j >= sign.size:
            return None  # still circling (or the data ends in the turn): wait for the exit
        if turn_total >= need:
            start, end = int(idx[i]), int(idx[last_good + 1]) + 2  # samples covered by the displacements
            end = min(end, x_m.size)
            cx, cy, r = fit_circle(x_m[start:end], y_m[start:end])
            radii = np.hypot(x_m[start:end] - cx, y_m[start:end] - cy)
            cv = float(radii.std() / max(radii.mean(), 1e-9))
            if p.min_radius_m <= r <= p.max_radius_m and cv <= p.max_radius_cv:
                return Loiter(start, end, cx, cy, r, cv, s, turn_total / (2 * np.pi))
        i = max(last_good + 1, i + 1)
    return None

"""GPS fixes: the true trajectory sampled at the receiver rate plus a slowly wandering offset.

Consumer GNSS error is dominated by a slowly varying bias (ionosphere, multipath, ephemeris), modelled per axis as a
first-order Gauss-Markov process of std `offset_std_m` and correlation time `offset_tau_s`, plus small white noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rssiloc.services.simulator.flight import Trajectory

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class GpsModel:
    rate_hz: float = 5.0
    offset_std_m: float = 1.1  # per horizontal axis: about 1.5 m horizontal RMS
    vertical_std_m: float = 2.0
    offset_tau_s: float = 120.0
    white_std_m: float = 0.15
    velocity_std_mps: float = 0.1


@dataclass
class Fixes:
    """GPS fixes in the local frame; arrays shape (F,). `step` indexes the trajectory sample of each fix."""

    t: Array  # s since start
    step: npt.NDArray[np.int64]
    x: Array  # m east of home (reported, with error)
    y: Array
    h: Array  # m above home (reported)
    ve: Array  # m/s
    vn: Array
    vd: Array
    heading_deg: Array  # air heading (yaw), degrees [0, 360)


def _gauss_markov(rng: np.random.Generator, n: int, std: float, rho: float) -> Array:
    e = rng.standard_normal(n) * std * np.sqrt(1.0 - rho * rho)
    e[0] = rng.standard_normal() * std  # start in the stationary distribution
    from scipy.signal import lfilter  # here: scipy.signal takes 0.76 s to import, paid by every simulator process

    return np.asarray(lfilter([1.0], [1.0, -rho], e), dtype=float)


@dataclass
class GpsErrors:
    """The receiver's error at each of F fixes (they do not depend on the trajectory): position offsets ex, ey, ez m
    and velocity noise dv (3, F) m/s (north, east, down)."""

    ex: Array
    ey: Array
    ez: Array
    dv: Array


def gps_errors(model: GpsModel, rng: np.random.Generator, n: int, every: int, dt: float) -> GpsErrors:
    """The error of `n` fixes `every` physics steps of `dt` s apart, drawn from `rng` in a fixed order."""
    rho = float(np.exp(-every * dt / model.offset_tau_s))
    ex = _gauss_markov(rng, n, model.offset_std_m, rho) + rng.standard_normal(n) * model.white_std_m
    ey = _gauss_markov(rng, n, model.offset_std_m, rho) + rng.standard_normal(n) * model.white_std_m
    ez = _gauss_markov(rng, n, model.vertical_std_m, rho) + rng.standard_normal(n) * model.white_std_m
    dv = rng.standard_normal((3, n)) * model.velocity_std_mps
    return GpsErrors(ex, ey, ez, dv)


def fix_every(model: GpsModel, dt: float) -> int:
    """Physics steps per fix."""
    return max(1, round(1.0 / (model.rate_hz * dt)))


def gps_fixes(traj: Trajectory, model: GpsModel, rng: np.random.Generator, dt: float) -> Fixes:
    """Sample `traj` (physics step `dt` s) at `model.rate_hz` and add the receiver's error."""
    every = fix_every(model, dt)
    step = np.arange(0, traj.t.size, every, dtype=np.int64)
    e = gps_errors(model, rng, step.size, every, dt)
    return Fixes(
        t=traj.t[step], step=step, x=traj.x[step] + e.ex, y=traj.y[step] + e.ey, h=traj.h[step] + e.ez,
        ve=traj.ve[step] + e.dv[0], vn=traj.vn[step] + e.dv[1], vd=-traj.vu[step] + e.dv[2],
        heading_deg=np.degrees(traj.yaw[step]) % 360.0,
    )

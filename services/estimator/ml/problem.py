"""The data of one ml fit as an immutable value: merged samples, censoring, the whitening chain, the prior.

The model: rssi_i = P0 - 10 n log10(d_i / d0) + tilt * q_i + e_i, d_i the slant range from sample i to (x, y);
q_i the receive antenna's pattern term (antenna.py with the attitude, else 10 log10(cos^2 el)). A fit's passes
differ only in the residual scale and the serial correlation: `with_scale` / `with_phi` give a new Problem (the
arrays are shared, never written), so a Problem is a pure function of its inputs and fits cannot leak into each other.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
import numpy.typing as npt

from rssiloc.services.estimator.ml.antenna import dipole_gain_db
from rssiloc.services.estimator.ml.decibel import LN10, ten_log10
from rssiloc.services.estimator.ml.prior import Prior
from rssiloc.services.estimator.ml.readings import Readings

Array = npt.NDArray[np.float64]
Axis = tuple[Array, Array, Array]
MIN_RANGE_M = 1.0  # the far-field model is meaningless closer than this
PHI_MAX = 0.95  # a stronger serial correlation than this is a fit failure, not shadowing
# Elevation pattern: gain tilt * 10 log10(cos^2 el), cos el = horizontal / slant range. A vertical dipole (on the
# rover and under the UAV) has its null overhead: the AERPAW runs read up to ~9 dB less directly above the rover
# than 50 m off. Linear in tilt, so the grid still solves (P0, n, tilt) in closed form. The prior keeps it near 0
# where the data do not ask for it (the simulator has an isotropic antenna).
COS2_MIN = 0.03  # cos^2 el floor (el ~ 80 deg): a real null is filled by the pattern's ripple and reflections
N_THETA = 5  # x, y, P0, n, tilt
FArray = npt.NDArray[np.floating]  # float64, or float32 where a grid works in it


def range_db(h2: FArray, dz2: FArray, d0: float) -> tuple[FArray, FArray]:
    """The slant range squared d2 (m^2, at least MIN_RANGE_M^2) from the horizontal range squared h2 and the height
    difference squared dz2 (shapes that broadcast), and the log-distance feature -10 log10(d / d0) (dB), in h2's
    dtype."""
    d2 = np.maximum(h2 + dz2, MIN_RANGE_M**2).astype(h2.dtype, copy=False)
    g = ten_log10(d2)
    g *= -0.5
    g += 10.0 * np.log10(d0)
    return d2, g


def elevation_db(h2: FArray, d2: FArray) -> FArray:
    """The elevation pattern's feature 10 log10(cos^2 el) (dB), cos^2 el = h2 / d2 floored at COS2_MIN."""
    return ten_log10(np.maximum(h2 / d2, COS2_MIN))


@dataclass(frozen=True, eq=False)
class Problem:
    """x, y, dz, r (M,) merged samples (local m, m above the transmitter, dB); hi/lo (M,) censored at the ceiling /
    floor (dB, +-inf when none); d0 m; the prior; `axis` the receive dipole's axis per sample (zn, ze, zd NED, each
    (M,)) when the attitude is known, else None (the elevation-only term). Derived: ex the exact (uncensored)
    samples, step (len(ex) - 1,) m between consecutive ones and its median; phi_i the AR(1) chain's coefficients;
    scale the dB unit the prior's rows are expressed in."""

    x: Array
    y: Array
    dz: Array
    dz2: Array
    r: Array
    hi: npt.NDArray[np.bool_]
    lo: npt.NDArray[np.bool_]
    ceiling: float
    floor: float
    d0: float
    prior: Prior
    axis: Axis | None
    ex: npt.NDArray[np.intp]
    step: Array
    step_med: float
    phi_i: Array
    scale: float = 1.0

    def with_scale(self, scale: float) -> Problem:
        return replace(self, scale=scale)

    def with_phi(self, phi: float) -> Problem:
        """The chain's coefficient per step: phi^(step / median step), phi clipped to [0, PHI_MAX]."""
        return replace(self, phi_i=np.clip(phi, 0.0, PHI_MAX) ** (self.step / self.step_med))

    def thinned(self, max_samples: int) -> Problem:
        """Every k-th merged sample (k the least that leaves at most `max_samples`), same prior, scale and limits,
        iid (phi 0); self when it is already that small. Deterministic: a pure function of the Problem."""
        k = -(-self.x.size // max_samples)
        if k <= 1:
            return self
        sl = slice(None, None, k)
        axis = None if self.axis is None else (self.axis[0][sl], self.axis[1][sl], self.axis[2][sl])
        rd = Readings(self.x[sl], self.y[sl], self.dz[sl], self.r[sl], ceiling_dbm=self.ceiling, floor_dbm=self.floor)
        return make_problem(rd, self.hi[sl], self.lo[sl], self.d0, self.prior, axis).with_scale(self.scale)

    def predict(self, th: Array, pattern_locates: bool = True) -> tuple[Array, Array]:
        """Predicted rssi (M,) and its Jacobian (M, 5) in (x_t, y_t, P0, n, tilt). `pattern_locates=False` drops the
        elevation term's position derivative from the Jacobian (see covariance.sandwich_cov)."""
        dx, dy = self.x - th[0], self.y - th[1]
        h2 = dx * dx + dy * dy
        d2, g = range_db(h2, self.dz2, self.d0)
        k = 10.0 * th[3] / LN10 / d2
        if self.axis is None:
            live = h2 / d2 > COS2_MIN
            q = elevation_db(h2, d2)
            # d q / d x_t = 10/ln10 * (-2 dx / h2 + 2 dx / d2), zero on the floor
            kq = np.where(live & pattern_locates, th[4] * 20.0 / LN10 * (1.0 / d2 - 1.0 / np.maximum(h2, 1e-9)), 0.0)
            jx, jy = (k + kq) * dx, (k + kq) * dy
        else:
            q, qe, qn = dipole_gain_db(*self.axis, -dx, -dy, self.dz, with_gradient=pattern_locates)
            jx, jy = k * dx, k * dy
            if qe is not None and qn is not None:
                jx, jy = jx + th[4] * qe, jy + th[4] * qn
        pred = th[2] + th[3] * g + th[4] * q
        jac = np.column_stack((jx, jy, np.ones_like(g), g, q))
        return pred, jac

    def predicted(self, th: Array) -> Array:
        """Predicted rssi (M,) alone: predict(th)[0] to the bit (the same operations), without the Jacobian's cost
        (the fit's scoring of candidates needs no derivatives)."""
        dx, dy = self.x - th[0], self.y - th[1]
        h2 = dx * dx + dy * dy
        d2, g = range_db(h2, self.dz2, self.d0)
        q = elevation_db(h2, d2) if self.axis is None else dipole_gain_db(*self.axis, -dx, -dy, self.dz)[0]
        return np.asarray(th[2] + th[3] * g + th[4] * q, dtype=float)

    @cached_property
    def _chain(self) -> tuple[Array, Array, Array, bool]:
        """The AR(1) chain's fixed parts, computed once per Problem (with_phi makes a new one): phi_i, its (., 1)
        column, the innovation scale 1 / sqrt(1 - phi_i^2) as a column, and whether every sample is exact."""
        c = 1.0 / np.sqrt(1.0 - self.phi_i**2)
        return c, self.phi_i[:, None], c[:, None], self.ex.size == self.x.size

    @cached_property
    def _censored(self) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
        """Indices of the samples censored at the ceiling and at the floor."""
        return np.flatnonzero(self.hi), np.flatnonzero(self.lo)

    def residuals(self, th: Array, pattern_locates: bool = True) -> tuple[Array, Array]:
        """Whitened residuals and Jacobian: exact chain, then censored hinges, then the three prior rows."""
        pred, jac = self.predict(th, pattern_locates)
        e = pred - self.r
        c, phi_col, c_col, all_exact = self._chain
        ee, je = (e, jac) if all_exact else (e[self.ex], jac[self.ex])  # the same values, without the copies
        hi, lo = self._censored
        m, nh, nl = ee.size, hi.size, lo.size
        # written in place into the outputs: the same operations as concatenating the parts, without their copies
        out_e, out_j = np.empty(m + nh + nl + 3), np.empty((m + nh + nl + 3, N_THETA))
        if m:
            out_e[0], out_j[0] = ee[0], je[0]
            np.multiply(np.subtract(ee[1:], self.phi_i * ee[:-1]), c, out=out_e[1:m])
            np.multiply(np.subtract(je[1:], phi_col * je[:-1]), c_col, out=out_j[1:m])
        out_e[m:m + nh] = np.minimum(pred[hi] - self.ceiling, 0.0)  # prediction below the ceiling: wrong side
        out_j[m:m + nh] = jac[hi] * (pred[hi] < self.ceiling)[:, None]
        out_e[m + nh:m + nh + nl] = np.maximum(pred[lo] - self.floor, 0.0)
        out_j[m + nh:m + nh + nl] = jac[lo] * (pred[lo] > self.floor)[:, None]
        p = self.prior
        out_e[-3:] = np.array([(th[2] - p.p0_dbm) / p.p0_sd_db, (th[3] - p.n) / p.n_sd,
                               (th[4] - p.tilt) / p.tilt_sd]) * self.scale
        out_j[-3:] = 0.0
        out_j[-3, 2], out_j[-2, 3], out_j[-1, 4] = self.scale / p.p0_sd_db, self.scale / p.n_sd, self.scale / p.tilt_sd
        return out_e, out_j


def make_problem(rd: Readings, hi: npt.NDArray[np.bool_], lo: npt.NDArray[np.bool_], d0: float, prior: Prior,
                 axis: Axis | None = None) -> Problem:
    """A Problem with iid residuals (phi 0) in unit scale from readings `rd` (its attitude unused: `axis` is the
    dipole's), hi / lo (N,) the readings censored at its ceiling / floor (None: no such limit)."""
    x, y, dz, r, ceiling, floor = rd.x_m, rd.y_m, rd.dz_m, rd.rssi_dbm, rd.ceiling_dbm, rd.floor_dbm
    ex = np.flatnonzero(~(hi | lo))
    step = np.sqrt(np.diff(x[ex]) ** 2 + np.diff(y[ex]) ** 2 + np.diff(dz[ex]) ** 2)
    step_med = float(np.median(step[step > 0])) if np.any(step > 0) else 1.0
    return Problem(x, y, dz, dz * dz, r, hi, lo, ceiling if ceiling is not None else np.inf,
                   floor if floor is not None else -np.inf, d0, prior, axis, ex, step, step_med, np.zeros(step.size))

"""Maximum-likelihood position, P0 and n in the dB domain, robust, with an honest covariance ("ml").

Model (the seed's eq. 2 with slant range): rssi_i = P0 - 10 n log10(d_i / d0) + e_i, d_i the 3-D distance from
sample i to the transmitter (x, y) at a known height. The unknowns theta = (x, y, P0, n); P0 and n have Gaussian
priors (a calibration's values when there is one, else a weak prior), so the fit self-calibrates when
calibration is absent or stale.

Pipeline (each step is its own module):
0. the power stream's latency behind the positions, self-calibrated (latency.py); a receive-antenna term joins the
   model, linear like P0 and n: with the aircraft's attitude on the samples, tilt * G_dipole(attitude, direction)
   (antenna.py; a prior holds tilt near 1, the dipole as mounted), else the elevation-only tilt * 10 log10(cos^2 el)
   (a prior holds it near 0 unless the data ask);
1. airborne samples only (segments.py); readings at the sensor's limits flagged as censored (censoring.py);
2. repeated positions merged (dedup.py): a 30 Hz log against a 3 Hz GPS is not 10x the evidence;
3. start: a coarse grid over the survey (and beyond it: the transmitter can be outside) where, for each grid
   point, P0 and n are solved in closed form (the model is linear in them); the best grid points, the strongest
   reading's position and any caller start (svd) are refined;
4. refine: scipy least_squares (trf, Huber loss at HUBER_K robust sigmas, analytic Jacobian) on residuals
   pre-whitened along the flight: shadowing is spatially correlated (exp(-d/D)), so consecutive readings are an
   AR(1) chain with phi_i = phi^(step_i / median step), phi the lag-1 autocorrelation of a first fit's residuals;
5. covariance: the sandwich H^-1 S H^-1 of the whitened, Huber-weighted scores, S summed over spatial cells a
   few correlation distances wide, so correlation left after whitening (crossings, revisits) still counts; then
   x COVERAGE_INFLATION (measured in
   bench/bench_accuracy.py on >= 200 simulated runs); the 2x2 position block in m^2 and its 95% circle radius;
6. mirror: samples on (or near) a line read the same from a point and its reflection across the line, so the fit
   is refined again from the solution's reflection across the samples' principal line; when that fit is a distinct
   point (outside the first's 95% ellipse) whose cost is within AMBIGUITY_CHI2 (deflated like the covariance) the
   solution is `ambiguous`: the mirror is reported, and the covariance and the 95% circle are widened to hold both.
Pure numpy/scipy; the caller gives local metres.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
from rssiloc.services.estimator.antenna import body_z_ned, dipole_gain_db
from rssiloc.services.estimator.calibration import D0_M
from rssiloc.services.estimator.censoring import censored_flags, detect_limits
from rssiloc.services.estimator.dedup import Merged, merge_repeated
from rssiloc.services.estimator.latency import best_lag, max_lag_samples, shift
from rssiloc.services.estimator.segments import airborne_mask
from rssiloc.services.estimator.uncertainty import CHI2_2_95, radius_for
from scipy.optimize import least_squares

Array = npt.NDArray[np.float64]
LN10 = float(np.log(10.0))
HUBER_K = 1.5  # robust sigmas: the classic 95%-efficient Huber point, outliers (NLOS, pattern nulls) down-weighted
MIN_RANGE_M = 1.0  # the far-field model is meaningless closer than this
GRID = 33  # per side: with the closed-form (P0, n) it costs GRID^2 * N flops, ~1 M for N = 1000
GRID_MARGIN = 0.5  # the grid extends the survey's box by this fraction on each side
GRID_STARTS = 3  # best distinct grid points refined
PHI_MAX = 0.95  # a stronger serial correlation than this is a fit failure, not shadowing
BLOCK_CORR = 4.0  # cell side in correlation distances: exp(-4) leaves 2% correlation between neighbouring cells
BLOCK_STEPS = 3.0  # ... and at least this many sample steps, so a cell holds a piece of track
COVERAGE_INFLATION = 3.2  # variance factor: bench_accuracy, 8 seeds x 3 scenarios needed 2.3-4.7 (see README)
MIN_SAMPLES = 8
# Elevation pattern: gain tilt * 10 log10(cos^2 el), cos el = horizontal / slant range. A vertical dipole (on the
# rover and under the UAV) has its null overhead: the AERPAW runs read up to ~9 dB less directly above the rover
# than 50 m off. Linear in tilt, so the grid still solves (P0, n, tilt) in closed form. The prior keeps it near 0
# where the data do not ask for it (the simulator has an isotropic antenna).
TILT_SD = 1.0  # two stacked half-wave dipoles: cos^2 each, so tilt ~ 1-2 is physical, > 3 is not
COS2_MIN = 0.03  # cos^2 el floor (el ~ 80 deg): a real null is filled by the pattern's ripple and reflections
N_THETA = 5  # x, y, P0, n, tilt
# With attitude: tilt scales the body-z dipole's gain (1 = the pattern as modelled). The prior lets the data
# scale it (another antenna, the airframe's shadow) without letting a few samples switch it off.
ATT_GAIN_SD = 0.5
MIN_ATTITUDE_FRAC = 0.5  # fewer samples with an attitude than this: the elevation-only term
GRID_CHUNK = 128  # grid points per block of the closed-form grid: bounds its memory at GRID_CHUNK x N
LAG_GRID = 17  # per side of the latency scan's grid: a quarter of the start grid's cost, per candidate lag
# The grid only ranks starting points (the refinement uses every sample): a strided subset this large ranks them as
# well, and keeps its cost (GRID^2 x samples) flat for a 10 Hz all-day log (1M samples: 13 s -> 0.3 s per grid)
GRID_MAX_SAMPLES = 20_000
# A fit takes at most this many samples (55 h at 1 Hz): a longer series is fitted as runs of k consecutive samples,
# each one reading (mean dB at the mean position; the attitude of its first). A 10 Hz all-day log's runs span a few
# metres, far inside the shadowing's correlation distance, so little is lost (bench/bench_offline.py
# --thinning-seeds 8: median error 2.64 -> 2.73 m at k = 5), while the fit's time and memory stop growing with N
# (1M samples: 27 s and ~800 MB whole). A run that straddles the sensor's floor or ceiling is no longer censored.
ML_MAX_SAMPLES = 200_000
# -2 log likelihood ratio (deflated by COVERAGE_INFLATION, as the covariance is inflated) below which the mirror is a
# candidate: at 5.9 the mirror's posterior odds are exp(-5.9 / 2) = 5%, so a 95% region must hold it
AMBIGUITY_CHI2 = 5.9
MIRROR_SCREEN_CHI2 = 50 * AMBIGUITY_CHI2  # the reflection's un-refined closed-form cost beyond this: not refined


@dataclass(frozen=True)
class Prior:
    """Gaussian priors on P0 (dBm at d0), n and the elevation-pattern exponent `tilt`; sd in dB and unitless."""

    p0_dbm: float
    p0_sd_db: float
    n: float
    n_sd: float
    tilt: float = 0.0
    tilt_sd: float = TILT_SD


@dataclass(frozen=True)
class MLSolution:
    """x, y local m; p0_dbm at d0_m, n; cov (5, 5) of (x, y, P0, n, tilt); cov_xy (2, 2) m^2; radius95_m;
    sigma_db robust residual scale; phi serial correlation used; n_used merged positions fitted (n_censored of
    them censored); cost the final robust cost."""

    x: float
    y: float
    p0_dbm: float
    d0_m: float
    n: float
    cov: Array
    cov_xy: Array
    radius95_m: float
    sigma_db: float
    phi: float
    n_used: int
    n_censored: int
    cost: float
    tilt: float = 0.0  # the pattern term's coefficient: the elevation exponent (gain tilt * 10 log10(cos^2 el)) or,
    # with attitude, the scale of the body-z dipole's gain (1 = as modelled)
    lag: int = 0  # samples the power stream was found to lag the positions (latency.py)
    attitude_pattern: bool = False  # the receive dipole's pattern came from the attitude (else elevation only)
    ambiguous: bool = False  # the mirror point (mirror_x, mirror_y local m) fits as well: cov_xy/radius95_m hold both
    mirror_x: float | None = None
    mirror_y: float | None = None
    mirror_chi2: float | None = None  # the mirror's deflated -2 log likelihood ratio to the solution (None: none)


def weak_prior(n_prior: float = 2.0, p0_guess_dbm: float = -60.0) -> Prior:
    """No calibration: P0 practically free (100 dB sd), n near n_prior (sd 0.5 spans open field to suburb)."""
    return Prior(p0_guess_dbm, 100.0, n_prior, 0.5)


class _Problem:
    """The data of one fit: merged samples, censoring, whitening chain; `axis` the receive dipole's axis per sample
    (zn, ze, zd NED, each (M,)) when the attitude is known, else None (the elevation-only pattern term)."""

    def __init__(self, x: Array, y: Array, dz: Array, r: Array, hi: npt.NDArray[np.bool_],
                 lo: npt.NDArray[np.bool_], ceiling: float | None, floor: float | None, d0: float,
                 prior: Prior, axis: tuple[Array, Array, Array] | None = None) -> None:
        self.x, self.y, self.dz, self.dz2, self.r = x, y, dz, dz * dz, r
        self.axis = axis
        self.hi, self.lo = hi, lo
        self.exact = ~(hi | lo)
        self.ceiling = ceiling if ceiling is not None else np.inf
        self.floor = floor if floor is not None else -np.inf
        self.d0 = d0
        self.prior = prior
        ex = np.flatnonzero(self.exact)
        self.ex = ex
        step = np.sqrt(np.diff(x[ex]) ** 2 + np.diff(y[ex]) ** 2 + np.diff(dz[ex]) ** 2)
        self.step = step
        self.step_med = float(np.median(step[step > 0])) if np.any(step > 0) else 1.0
        self.phi_i = np.zeros(step.size)
        self.scale = 1.0  # dB: prior residuals are expressed in this unit

    def set_phi(self, phi: float) -> None:
        self.phi_i = np.clip(phi, 0.0, PHI_MAX) ** (self.step / self.step_med)

    def predict(self, th: Array, pattern_locates: bool = True) -> tuple[Array, Array]:
        """Predicted rssi (M,) and its Jacobian (M, 5) in (x_t, y_t, P0, n, tilt). `pattern_locates=False` drops the
        elevation term's position derivative from the Jacobian (see _sandwich_cov)."""
        dx, dy = self.x - th[0], self.y - th[1]
        h2 = dx * dx + dy * dy
        d2 = np.maximum(h2 + self.dz2, MIN_RANGE_M**2)
        g = -5.0 * np.log10(d2) + 10.0 * np.log10(self.d0)  # -10 log10(d / d0)
        k = 10.0 * th[3] / LN10 / d2
        if self.axis is None:
            c2 = h2 / d2
            live = c2 > COS2_MIN
            q = 10.0 * np.log10(np.maximum(c2, COS2_MIN))  # 10 log10(cos^2 el)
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

    def residuals(self, th: Array, pattern_locates: bool = True) -> tuple[Array, Array]:
        """Whitened residuals and Jacobian: exact chain, then censored hinges, then the two prior rows."""
        pred, jac = self.predict(th, pattern_locates)
        e = pred - self.r
        ex = self.ex
        ee, je = e[ex], jac[ex]
        c = 1.0 / np.sqrt(1.0 - self.phi_i**2)
        we = np.concatenate((ee[:1], (ee[1:] - self.phi_i * ee[:-1]) * c))
        wj = np.vstack((je[:1], (je[1:] - self.phi_i[:, None] * je[:-1]) * c[:, None]))
        hi_e = np.minimum(pred[self.hi] - self.ceiling, 0.0)  # prediction below the ceiling: wrong side
        hi_j = jac[self.hi] * (pred[self.hi] < self.ceiling)[:, None]
        lo_e = np.maximum(pred[self.lo] - self.floor, 0.0)
        lo_j = jac[self.lo] * (pred[self.lo] > self.floor)[:, None]
        p = self.prior
        pr_e = np.array([(th[2] - p.p0_dbm) / p.p0_sd_db, (th[3] - p.n) / p.n_sd, (th[4] - p.tilt) / p.tilt_sd])
        pr_e = pr_e * self.scale
        pr_j = np.zeros((3, N_THETA))
        pr_j[0, 2], pr_j[1, 3], pr_j[2, 4] = self.scale / p.p0_sd_db, self.scale / p.n_sd, self.scale / p.tilt_sd
        return np.concatenate((we, hi_e, lo_e, pr_e)), np.vstack((wj, hi_j, lo_j, pr_j))


def _closed_form_grid(pb: _Problem, gx: Array, gy: Array) -> tuple[Array, Array, Array, Array]:
    """For grid points (G,): the least-squares P0, n, tilt (with priors) and cost over the exact samples (a strided
    subset of GRID_MAX_SAMPLES of them when there are more)."""
    ex = pb.ex if pb.ex.size <= GRID_MAX_SAMPLES else pb.ex[:: -(-pb.ex.size // GRID_MAX_SAMPLES)]
    x, y, dz, r = pb.x[ex], pb.y[ex], pb.dz[ex], pb.r[ex]
    axis = None if pb.axis is None else tuple(v[ex][None, :] for v in pb.axis)
    m = float(x.size)
    s, p = pb.scale, pb.prior
    w = np.array([(s / p.p0_sd_db) ** 2, (s / p.n_sd) ** 2, (s / p.tilt_sd) ** 2])
    mu = np.array([p.p0_dbm, p.n, p.tilt])
    a = np.empty((gx.size, 3, 3))
    b = np.empty((gx.size, 3))
    for lo in range(0, gx.size, GRID_CHUNK):  # blocks of grid points: memory GRID_CHUNK x M, not G x M
        sl = slice(lo, lo + GRID_CHUNK)
        ddx, ddy = gx[sl, None] - x[None, :], gy[sl, None] - y[None, :]
        h2 = ddx * ddx + ddy * ddy
        d2 = np.maximum(h2 + dz[None, :] ** 2, MIN_RANGE_M**2)
        g = -5.0 * np.log10(d2) + 10.0 * np.log10(pb.d0)  # (B, M)
        if axis is None:
            q = 10.0 * np.log10(np.maximum(h2 / d2, COS2_MIN))  # (B, M)
        else:
            q = dipole_gain_db(axis[0], axis[1], axis[2], ddx, ddy, dz[None, :], dtype=np.float32)[0]
        del ddx, ddy, h2, d2
        a[sl, 0, 0] = m + w[0]
        a[sl, 0, 1] = a[sl, 1, 0] = g.sum(1)
        a[sl, 0, 2] = a[sl, 2, 0] = q.sum(1)
        a[sl, 1, 1] = (g * g).sum(1) + w[1]
        a[sl, 1, 2] = a[sl, 2, 1] = (g * q).sum(1)
        a[sl, 2, 2] = (q * q).sum(1) + w[2]
        b[sl] = np.column_stack((np.full(g.shape[0], r.sum()), g @ r, q @ r))
    b += w * mu
    th = np.asarray(np.linalg.solve(a, b[:, :, None])[:, :, 0], dtype=float)
    # sum (r - P0 - n g - tilt q)^2 + sum w (th - mu)^2 = r'r + w mu'mu - 2 b'th + th' A th, and A th = b
    cost: Array = float(r @ r) + float(w @ (mu * mu)) - np.einsum("gi,gi->g", b, th)
    return th[:, 0], th[:, 1], th[:, 2], cost


def _grid_starts(pb: _Problem, size: int = GRID, n_starts: int = GRID_STARTS) -> list[Array]:
    x0, x1, y0, y1 = pb.x.min(), pb.x.max(), pb.y.min(), pb.y.max()
    span = max(x1 - x0, y1 - y0, 50.0)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    half = span * (0.5 + GRID_MARGIN)
    ax = np.linspace(cx - half, cx + half, size)
    ay = np.linspace(cy - half, cy + half, size)
    gx, gy = (v.ravel() for v in np.meshgrid(ax, ay))
    p0, n, tilt, cost = _closed_form_grid(pb, gx, gy)
    n_lo, n_hi = 0.8, 8.0  # a grid point that needs an unphysical n is not a start
    cost = np.where((n >= n_lo) & (n <= n_hi), cost, np.inf)
    starts: list[Array] = []
    cell = 2 * half / (size - 1)
    for k in np.argsort(cost):
        if not np.isfinite(cost[k]) or len(starts) == n_starts:
            break
        if all(np.hypot(gx[k] - s[0], gy[k] - s[1]) > 2.5 * cell for s in starts):
            starts.append(np.array([gx[k], gy[k], p0[k], n[k], tilt[k]]))
    return starts


def _lag1(e: Array, step: Array, step_med: float) -> float:
    """Lag-1 autocorrelation of residuals along the chain, from pairs about one median step apart (robust: trimmed
    to |e| < 3 MAD-sigmas so an outlier burst does not fake a correlation)."""
    if e.size < 10:
        return 0.0
    s = 1.4826 * float(np.median(np.abs(e - np.median(e)))) or 1.0
    a, b = e[:-1], e[1:]
    ok = (np.abs(a) < 3 * s) & (np.abs(b) < 3 * s) & (step > 0.5 * step_med) & (step < 2.0 * step_med)
    if ok.sum() < 10:
        return 0.0
    a, b = a[ok] - a[ok].mean(), b[ok] - b[ok].mean()
    return float(np.clip((a @ b) / np.sqrt((a @ a) * (b @ b)), 0.0, PHI_MAX))


def _robust_sigma(e: Array) -> float:
    return max(1.4826 * float(np.median(np.abs(e - np.median(e)))), 0.1)


def _refine(pb: _Problem, start: Array, f_scale: float) -> tuple[Array, float]:
    last: dict[bytes, tuple[Array, Array]] = {}

    def evaluate(th: Array) -> tuple[Array, Array]:
        # least_squares asks for the residuals and then the Jacobian at the same point: compute them once
        key = np.asarray(th, dtype=float).tobytes()
        if key not in last:
            last.clear()
            last[key] = pb.residuals(th)
        return last[key]

    fit = least_squares(lambda th: evaluate(th)[0], start, jac=lambda th: evaluate(th)[1], method="trf",
                        loss="huber", f_scale=f_scale, x_scale="jac", max_nfev=200)
    return fit.x, float(fit.cost)


def _block_ids(pb: _Problem, cell_m: float) -> npt.NDArray[np.int64]:
    """Spatial cell (square of side cell_m) of every exact (chain) sample: scores in one cell are summed before the
    outer product, so readings that share shadowing (crossings, revisits, repeated loiter turns) count once."""
    x, y = pb.x[pb.ex], pb.y[pb.ex]
    keys = np.column_stack((np.floor(x / cell_m), np.floor(y / cell_m))).astype(np.int64)
    return np.asarray(np.unique(keys, axis=0, return_inverse=True)[1].reshape(-1), dtype=np.int64)


def _sandwich_cov(pb: _Problem, th: Array, f_scale: float, cell_m: float) -> Array:
    """Cluster-robust sandwich covariance (5, 5): H = J' W J (Huber weights W), S = sum over spatial cells of the
    cell's summed scores' outer product, plus the censored and prior rows as independent.

    The elevation term's position derivative grows as 1 / horizontal range^2 near overhead: taken at face value, the
    few samples that pass over the transmitter would claim to pin it to metres, which the antenna patterns of real
    aircraft (and NLOS) do not honour. The covariance therefore credits the pattern with explaining power, not with
    locating: its position derivative is left out here (the fit itself keeps it)."""
    e, j = pb.residuals(th, pattern_locates=False)
    w = np.where(np.abs(e) <= f_scale, 1.0, f_scale / np.maximum(np.abs(e), 1e-12))
    h = j.T @ (w[:, None] * j)
    sc = j * (w * e)[:, None]  # (R, 5) scores
    m_chain = pb.ex.size
    ids = _block_ids(pb, cell_m)
    g = np.zeros((int(ids.max()) + 1, N_THETA))
    np.add.at(g, ids, sc[:m_chain])
    rest = sc[m_chain:]
    s = g.T @ g + rest.T @ rest
    n_blocks = g.shape[0]
    hinv = np.linalg.pinv(h)
    # the cluster-robust small-sample factor G / (G - 1): few cells make S noisy and low
    return np.asarray(hinv @ s @ hinv * n_blocks / max(n_blocks - 1.0, 1.0), dtype=float)


def _local_scale(pb: _Problem, th: Array) -> float:
    """Robust residual scale (dB) at the best point of a fine closed-form grid around a coarse grid point th: the
    coarse grid's spacing alone (~10-20 m) changes the scale more than a wrong pairing does."""
    half = max(pb.x.max() - pb.x.min(), pb.y.max() - pb.y.min(), 50.0) * (0.5 + GRID_MARGIN) / (LAG_GRID - 1)
    ax = np.linspace(-half, half, 7)
    gx, gy = (v.ravel() for v in np.meshgrid(th[0] + ax, th[1] + ax))
    p0, n, tilt, cost = _closed_form_grid(pb, gx, gy)
    k = int(np.argmin(cost))
    return _robust_sigma(pb.predict(np.array([gx[k], gy[k], p0[k], n[k], tilt[k]]))[0][pb.ex] - pb.r[pb.ex])


def _axis(att: Array | None) -> tuple[Array, Array, Array] | None:
    """The dipole axis per sample from (N, 3) roll, pitch, yaw rad (NaN rows: level flight), or None when fewer
    than MIN_ATTITUDE_FRAC of the samples have an attitude."""
    if att is None or att.shape[0] == 0:
        return None
    known = np.all(np.isfinite(att), axis=1)
    if known.mean() < MIN_ATTITUDE_FRAC:
        return None
    a = np.where(known[:, None], att, 0.0)
    return body_z_ned(a[:, 0], a[:, 1], a[:, 2])


def _prepare(x_m: Array, y_m: Array, dz_m: Array, rssi_dbm: Array, prior: Prior, d0_m: float,
             ceiling_dbm: float | None, floor_dbm: float | None, att: Array | None = None
             ) -> tuple[_Problem, Merged, npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """Airborne samples, censoring, merged repeats -> the fit's problem (and the merge and censored groups).
    att: (N, 3) roll, pitch, yaw rad per sample or None."""
    air = airborne_mask(dz_m)
    x_m, y_m, dz_m, rssi_dbm = x_m[air], y_m[air], dz_m[air], rssi_dbm[air]
    att = None if att is None else att[air]
    limits = detect_limits(rssi_dbm, ceiling_dbm, floor_dbm)
    at_hi, at_lo = censored_flags(rssi_dbm, limits)
    mg = merge_repeated(x_m, y_m, dz_m, rssi_dbm, at_hi | at_lo)
    if mg.x.size < MIN_SAMPLES:
        raise ValueError(f"need at least {MIN_SAMPLES} distinct airborne positions, got {mg.x.size}")
    # a group mostly at a limit is censored at that limit; its mean (pulled by the limit) is not a reading
    grp_hi = np.zeros(mg.x.size, dtype=bool)
    grp_lo = np.zeros(mg.x.size, dtype=bool)
    if limits.ceiling_dbm is not None:
        grp_hi = (mg.censored_frac >= 0.5) & (mg.rssi_dbm >= 0.5 * (limits.ceiling_dbm + float(np.median(mg.rssi_dbm))))
    if limits.floor_dbm is not None:
        grp_lo = (mg.censored_frac >= 0.5) & ~grp_hi
    axis = _axis(None if att is None else att[mg.first])
    if axis is not None:  # the dipole as mounted, scaled by the data
        prior = replace(prior, tilt=1.0, tilt_sd=ATT_GAIN_SD)
    pb = _Problem(mg.x, mg.y, mg.dz, mg.rssi_dbm, grp_hi, grp_lo, limits.ceiling_dbm, limits.floor_dbm, d0_m, prior,
                  axis)
    if pb.ex.size < MIN_SAMPLES:
        raise ValueError("too few uncensored readings")
    return pb, mg, grp_hi, grp_lo


def ml_estimate(x_m: Array, y_m: Array, dz_m: Array, rssi_dbm: Array, prior: Prior, d0_m: float = D0_M,
                starts: list[tuple[float, float]] | None = None, ceiling_dbm: float | None = None,
                floor_dbm: float | None = None, estimate_lag: bool = True,
                sample_interval_s: float | None = None, attitude_rad: Array | None = None) -> MLSolution:
    """Fit (x, y, P0, n, tilt). x, y (N,) local m; dz (N,) receiver height above the transmitter, m; rssi (N,)
    dB(m); prior on P0/n; starts: extra (x, y) starting points (e.g. the svd solution); estimate_lag: self-calibrate
    the power stream's latency (latency.py; the arrays must then be in time order) up to MAX_LAG_S, given the median
    `sample_interval_s` between readings (None: unknown, every candidate); attitude_rad: (N, 3) roll, pitch, yaw of
    the aircraft at each sample (NaN where unknown) for the receive dipole's pattern. Raises ValueError with fewer
    than MIN_SAMPLES distinct airborne positions."""
    x_m, y_m, dz_m, rssi_dbm = (np.asarray(v, dtype=float) for v in (x_m, y_m, dz_m, rssi_dbm))
    ok = np.isfinite(x_m) & np.isfinite(y_m) & np.isfinite(dz_m) & np.isfinite(rssi_dbm)
    x_m, y_m, dz_m, rssi_dbm = x_m[ok], y_m[ok], dz_m[ok], rssi_dbm[ok]
    att = None if attitude_rad is None else np.asarray(attitude_rad, dtype=float).reshape(-1, 3)[ok]
    if x_m.size > ML_MAX_SAMPLES:  # runs of k consecutive samples as one (see ML_MAX_SAMPLES)
        k = -(-x_m.size // ML_MAX_SAMPLES)
        m = x_m.size // k * k
        x_m, y_m, dz_m, rssi_dbm = (v[:m].reshape(-1, k).mean(axis=1) for v in (x_m, y_m, dz_m, rssi_dbm))
        att = None if att is None else att[:m:k]
        sample_interval_s = None if sample_interval_s is None else sample_interval_s * k
    att_used = att  # the attitude rides with the positions through the latency shift

    def quick_scale(x: Array, y: Array, dz: Array, r: Array) -> float:
        try:
            q = _prepare(x, y, dz, r, prior, d0_m, ceiling_dbm, floor_dbm,
                         None if att is None else att[: x.size])[0]
        except ValueError:
            return float("inf")
        st = _grid_starts(q, LAG_GRID, 1)
        return _local_scale(q, st[0]) if st else float("inf")

    lag, _s, _s0 = (best_lag(x_m, y_m, dz_m, rssi_dbm, quick_scale, max_lag_samples(sample_interval_s))
                    if estimate_lag else (0, 0.0, 0.0))
    x_m, y_m, dz_m, rssi_dbm = shift(x_m, y_m, dz_m, rssi_dbm, lag)
    if att_used is not None:
        att_used = att_used[: x_m.size]
    pb, mg, grp_hi, grp_lo = _prepare(x_m, y_m, dz_m, rssi_dbm, prior, d0_m, ceiling_dbm, floor_dbm, att_used)

    # pass 1: iid residuals, scale from the best grid point's closed-form fit
    cands = _grid_starts(pb)
    i0 = pb.ex[int(np.argmax(pb.r[pb.ex]))]
    for sx, sy in [(float(pb.x[i0]), float(pb.y[i0])), *(starts or [])]:
        if np.isfinite(sx) and np.isfinite(sy):
            p0, n, tilt, _c = _closed_form_grid(pb, np.array([sx]), np.array([sy]))
            cands.append(np.array([sx, sy, float(np.clip(p0[0], -200, 50)), float(np.clip(n[0], 1.0, 6.0)),
                                   float(np.clip(tilt[0], -3.0, 3.0))]))
    best: tuple[Array, float] | None = None
    for c in cands:
        e0 = pb.predict(c)[0][pb.ex] - pb.r[pb.ex]
        pb.scale = _robust_sigma(e0)
        th, _cost = _refine(pb, c, HUBER_K * pb.scale)
        e = pb.predict(th)[0][pb.ex] - pb.r[pb.ex]
        # compare candidates on one yardstick: the robust scale of their residuals
        score = _robust_sigma(e)
        if best is None or score < best[1]:
            best = (th, score)
    assert best is not None
    th = best[0]
    # pass 2: serial correlation from pass 1's residuals, then the whitened fit (scale of the whitened residuals)
    e = pb.predict(th)[0][pb.ex] - pb.r[pb.ex]
    phi = _lag1(e, pb.step, pb.step_med)
    pb.set_phi(phi)
    pb.scale = _robust_sigma(e)
    for _ in range(2):  # the whitened scale depends on the fit; two rounds settle it
        wres = pb.residuals(th)[0][: pb.ex.size]
        pb.scale = _robust_sigma(wres)
        th, cost = _refine(pb, th, HUBER_K * pb.scale)
    corr_m = -pb.step_med / np.log(max(phi, 1e-3))  # exp(-step / D) = phi: the shadowing's correlation distance
    cell = max(BLOCK_CORR * corr_m, BLOCK_STEPS * pb.step_med)
    mirror = _mirror_fit(pb, th)
    if mirror is not None and mirror[1] < cost:  # the reflection's basin is deeper: the first fit was the wrong side
        (th, cost), mirror = mirror, (th, cost)
    cov = _sandwich_cov(pb, th, HUBER_K * pb.scale, cell) * COVERAGE_INFLATION
    cov_xy = 0.5 * (cov[:2, :2] + cov[:2, :2].T)
    r95 = radius_for(cov_xy)
    amb: dict[str, object] = {}
    if mirror is not None:
        th_m, cost_m = mirror
        chi2 = 2.0 * (cost_m - cost) / pb.scale**2 / COVERAGE_INFLATION
        dd = th_m[:2] - th[:2]
        distinct = float(dd @ np.linalg.pinv(cov_xy) @ dd) > CHI2_2_95  # outside the 95% ellipse already
        amb = {"mirror_chi2": float(chi2)}
        if distinct and chi2 < AMBIGUITY_CHI2:
            cov_m = _sandwich_cov(pb, th_m, HUBER_K * pb.scale, cell)[:2, :2] * COVERAGE_INFLATION
            cov_m = 0.5 * (cov_m + cov_m.T)
            # either point may be the truth: the second moment about the reported one of an even mixture of both
            cov_xy = 0.5 * (cov_xy + cov_m + np.outer(dd, dd))
            cov[:2, :2] = cov_xy
            # the circle about the solution that holds the mirror's own 95% circle (and, being larger, its own)
            r95 = max(r95, float(np.hypot(*dd)) + radius_for(cov_m))
            amb.update(ambiguous=True, mirror_x=float(th_m[0]), mirror_y=float(th_m[1]))
    return MLSolution(float(th[0]), float(th[1]), float(th[2]), d0_m, float(th[3]), cov, cov_xy,
                      r95, float(_robust_sigma(e)), float(phi), int(mg.x.size),
                      int(grp_hi.sum() + grp_lo.sum()), cost, float(th[4]), int(lag), pb.axis is not None,
                      **amb)  # type: ignore[arg-type]


def principal_line(x: Array, y: Array) -> tuple[Array, Array]:
    """The samples' (N,) m principal line: its centroid (2,) and unit direction (2,) (the first singular vector)."""
    c = np.array([x.mean(), y.mean()])
    _u, _s, vt = np.linalg.svd(np.column_stack((x - c[0], y - c[1])), full_matrices=False)
    return c, vt[0]


def reflect(px: float, py: float, centre: Array, direction: Array) -> tuple[float, float]:
    """(px, py) reflected across the line through `centre` along unit `direction`, m."""
    v = np.array([px, py]) - centre
    m = centre + 2.0 * (v @ direction) * direction - v
    return float(m[0]), float(m[1])


def _mirror_fit(pb: _Problem, th: Array) -> tuple[Array, float] | None:
    """The fit refined from th's reflection across the exact samples' principal line: (theta, cost), or None when
    the reflection is within a metre of th (it sits on the line: no other side)."""
    c, u = principal_line(pb.x[pb.ex], pb.y[pb.ex])
    mx, my = reflect(float(th[0]), float(th[1]), c, u)
    if np.hypot(mx - th[0], my - th[1]) < 1.0 or not (np.isfinite(mx) and np.isfinite(my)):
        return None
    # screen first with the closed-form (P0, n, tilt) at both points, O(N): on a survey that covers both sides the
    # reflection is hopeless by orders of magnitude, and the refine it saves is ~20% of the whole fit
    cost = _closed_form_grid(pb, np.array([th[0], mx]), np.array([th[1], my]))[3]
    if (cost[1] - cost[0]) / pb.scale**2 / COVERAGE_INFLATION > MIRROR_SCREEN_CHI2:
        return None
    return _refine(pb, np.array([mx, my, *th[2:]]), HUBER_K * pb.scale)

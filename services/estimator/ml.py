"""Maximum-likelihood position, P0 and n in the dB domain, robust, with an honest covariance ("ml").

Model (the seed's eq. 2 with slant range): rssi_i = P0 - 10 n log10(d_i / d0) + e_i, d_i the 3-D distance from
sample i to the transmitter (x, y) at a known height. The unknowns theta = (x, y, P0, n); P0 and n have Gaussian
priors (a calibration's values when there is one, else a weak prior), so the fit self-calibrates when
calibration is absent or stale.

Pipeline (each step is its own module):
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
   bench/bench_accuracy.py on >= 200 simulated runs); the 2x2 position block in m^2 and its 95% circle radius.
Pure numpy/scipy; the caller gives local metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from services.estimator.calibration import D0_M
from services.estimator.censoring import censored_flags, detect_limits
from services.estimator.dedup import merge_repeated
from services.estimator.segments import airborne_mask
from services.estimator.uncertainty import radius_for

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


@dataclass(frozen=True)
class Prior:
    """Gaussian priors on P0 (dBm at d0) and n; sd in dB and unitless."""

    p0_dbm: float
    p0_sd_db: float
    n: float
    n_sd: float


@dataclass(frozen=True)
class MLSolution:
    """x, y local m; p0_dbm at d0_m, n; cov (4, 4) of (x, y, P0, n); cov_xy (2, 2) m^2; radius95_m; sigma_db robust
    residual scale; phi serial correlation used; n_used merged positions fitted (n_censored of them censored);
    cost the final robust cost."""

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


def weak_prior(n_prior: float = 2.0, p0_guess_dbm: float = -60.0) -> Prior:
    """No calibration: P0 practically free (100 dB sd), n near n_prior (sd 0.5 spans open field to suburb)."""
    return Prior(p0_guess_dbm, 100.0, n_prior, 0.5)


class _Problem:
    """The data of one fit: merged samples, censoring, whitening chain."""

    def __init__(self, x: Array, y: Array, dz: Array, r: Array, hi: npt.NDArray[np.bool_],
                 lo: npt.NDArray[np.bool_], ceiling: float | None, floor: float | None, d0: float,
                 prior: Prior) -> None:
        self.x, self.y, self.dz2, self.r = x, y, dz * dz, r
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

    def predict(self, th: Array) -> tuple[Array, Array]:
        """Predicted rssi (M,) and its Jacobian (M, 4)."""
        dx, dy = self.x - th[0], self.y - th[1]
        d2 = np.maximum(dx * dx + dy * dy + self.dz2, MIN_RANGE_M**2)
        g = -5.0 * np.log10(d2) + 10.0 * np.log10(self.d0)  # -10 log10(d / d0)
        pred = th[2] + th[3] * g
        k = 10.0 * th[3] / LN10 / d2
        jac = np.column_stack((k * dx, k * dy, np.ones_like(g), g))  # d pred / d(x_t, y_t, P0, n)
        return pred, jac

    def residuals(self, th: Array) -> tuple[Array, Array]:
        """Whitened residuals and Jacobian: exact chain, then censored hinges, then the two prior rows."""
        pred, jac = self.predict(th)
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
        pr_e = np.array([(th[2] - p.p0_dbm) / p.p0_sd_db, (th[3] - p.n) / p.n_sd]) * self.scale
        pr_j = np.array([[0, 0, self.scale / p.p0_sd_db, 0], [0, 0, 0, self.scale / p.n_sd]], dtype=float)
        return np.concatenate((we, hi_e, lo_e, pr_e)), np.vstack((wj, hi_j, lo_j, pr_j))


def _closed_form_grid(pb: _Problem, gx: Array, gy: Array) -> tuple[Array, Array, Array]:
    """For grid points (G,): the least-squares P0, n (with priors) and cost over the exact samples."""
    ex = pb.ex
    x, y, dz2, r = pb.x[ex], pb.y[ex], pb.dz2[ex], pb.r[ex]
    d2 = (gx[:, None] - x[None, :]) ** 2 + (gy[:, None] - y[None, :]) ** 2 + dz2[None, :]
    g = -5.0 * np.log10(np.maximum(d2, MIN_RANGE_M**2)) + 10.0 * np.log10(pb.d0)  # (G, M)
    m = float(x.size)
    s = pb.scale
    wp, wn = (s / pb.prior.p0_sd_db) ** 2, (s / pb.prior.n_sd) ** 2
    sg, sgg, sgr = g.sum(1), (g * g).sum(1), g @ r
    sr, srr = float(r.sum()), float(r @ r)
    a11, a12, a22 = m + wp, sg, sgg + wn
    b1, b2 = sr + wp * pb.prior.p0_dbm, sgr + wn * pb.prior.n
    det = a11 * a22 - a12 * a12
    p0 = (a22 * b1 - a12 * b2) / det
    n = (a11 * b2 - a12 * b1) / det
    # sum (r - p0 - n g)^2 expanded, plus the prior terms
    cost = (srr - 2 * p0 * sr - 2 * n * sgr + m * p0 * p0 + 2 * p0 * n * sg + n * n * sgg
            + wp * (p0 - pb.prior.p0_dbm) ** 2 + wn * (n - pb.prior.n) ** 2)
    return p0, n, cost


def _grid_starts(pb: _Problem) -> list[Array]:
    x0, x1, y0, y1 = pb.x.min(), pb.x.max(), pb.y.min(), pb.y.max()
    span = max(x1 - x0, y1 - y0, 50.0)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    half = span * (0.5 + GRID_MARGIN)
    ax = np.linspace(cx - half, cx + half, GRID)
    ay = np.linspace(cy - half, cy + half, GRID)
    gx, gy = (v.ravel() for v in np.meshgrid(ax, ay))
    p0, n, cost = _closed_form_grid(pb, gx, gy)
    n_lo, n_hi = 0.8, 8.0  # a grid point that needs an unphysical n is not a start
    cost = np.where((n >= n_lo) & (n <= n_hi), cost, np.inf)
    starts: list[Array] = []
    cell = 2 * half / (GRID - 1)
    for k in np.argsort(cost):
        if not np.isfinite(cost[k]) or len(starts) == GRID_STARTS:
            break
        if all(np.hypot(gx[k] - s[0], gy[k] - s[1]) > 2.5 * cell for s in starts):
            starts.append(np.array([gx[k], gy[k], p0[k], n[k]]))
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
    fit = least_squares(lambda th: pb.residuals(th)[0], start, jac=lambda th: pb.residuals(th)[1], method="trf",
                        loss="huber", f_scale=f_scale, x_scale="jac", max_nfev=200)
    return fit.x, float(fit.cost)


def _block_ids(pb: _Problem, cell_m: float) -> npt.NDArray[np.int64]:
    """Spatial cell (square of side cell_m) of every exact (chain) sample: scores in one cell are summed before the
    outer product, so readings that share shadowing (crossings, revisits, repeated loiter turns) count once."""
    x, y = pb.x[pb.ex], pb.y[pb.ex]
    keys = np.column_stack((np.floor(x / cell_m), np.floor(y / cell_m))).astype(np.int64)
    return np.asarray(np.unique(keys, axis=0, return_inverse=True)[1].reshape(-1), dtype=np.int64)


def _sandwich_cov(pb: _Problem, th: Array, f_scale: float, cell_m: float) -> Array:
    """Cluster-robust sandwich covariance (4, 4): H = J' W J (Huber weights W), S = sum over spatial cells of the
    cell's summed scores' outer product, plus the censored and prior rows as independent."""
    e, j = pb.residuals(th)
    w = np.where(np.abs(e) <= f_scale, 1.0, f_scale / np.maximum(np.abs(e), 1e-12))
    h = j.T @ (w[:, None] * j)
    sc = j * (w * e)[:, None]  # (R, 4) scores
    m_chain = pb.ex.size
    ids = _block_ids(pb, cell_m)
    g = np.zeros((int(ids.max()) + 1, 4))
    np.add.at(g, ids, sc[:m_chain])
    rest = sc[m_chain:]
    s = g.T @ g + rest.T @ rest
    n_blocks = g.shape[0]
    hinv = np.linalg.pinv(h)
    # the cluster-robust small-sample factor G / (G - 1): few cells make S noisy and low
    return np.asarray(hinv @ s @ hinv * n_blocks / max(n_blocks - 1.0, 1.0), dtype=float)


def ml_estimate(x_m: Array, y_m: Array, dz_m: Array, rssi_dbm: Array, prior: Prior, d0_m: float = D0_M,
                starts: list[tuple[float, float]] | None = None, ceiling_dbm: float | None = None,
                floor_dbm: float | None = None) -> MLSolution:
    """Fit (x, y, P0, n). x, y (N,) local m; dz (N,) receiver height above the transmitter, m; rssi (N,) dB(m);
    prior on P0/n; starts: extra (x, y) starting points (e.g. the svd solution). Raises ValueError with fewer than
    MIN_SAMPLES distinct airborne positions."""
    x_m, y_m, dz_m, rssi_dbm = (np.asarray(v, dtype=float) for v in (x_m, y_m, dz_m, rssi_dbm))
    ok = np.isfinite(x_m) & np.isfinite(y_m) & np.isfinite(dz_m) & np.isfinite(rssi_dbm)
    x_m, y_m, dz_m, rssi_dbm = x_m[ok], y_m[ok], dz_m[ok], rssi_dbm[ok]
    air = airborne_mask(dz_m)
    x_m, y_m, dz_m, rssi_dbm = x_m[air], y_m[air], dz_m[air], rssi_dbm[air]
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
    pb = _Problem(mg.x, mg.y, mg.dz, mg.rssi_dbm, grp_hi, grp_lo, limits.ceiling_dbm, limits.floor_dbm, d0_m, prior)
    if pb.ex.size < MIN_SAMPLES:
        raise ValueError("too few uncensored readings")

    # pass 1: iid residuals, scale from the best grid point's closed-form fit
    cands = _grid_starts(pb)
    i0 = pb.ex[int(np.argmax(pb.r[pb.ex]))]
    for sx, sy in [(float(pb.x[i0]), float(pb.y[i0])), *(starts or [])]:
        if np.isfinite(sx) and np.isfinite(sy):
            p0, n, _c = _closed_form_grid(pb, np.array([sx]), np.array([sy]))
            cands.append(np.array([sx, sy, float(np.clip(p0[0], -200, 50)), float(np.clip(n[0], 1.0, 6.0))]))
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
    cov = _sandwich_cov(pb, th, HUBER_K * pb.scale, cell) * COVERAGE_INFLATION
    cov_xy = 0.5 * (cov[:2, :2] + cov[:2, :2].T)
    return MLSolution(float(th[0]), float(th[1]), float(th[2]), d0_m, float(th[3]), cov, cov_xy,
                      radius_for(cov_xy), float(_robust_sigma(e)), float(phi), int(mg.x.size),
                      int(grp_hi.sum() + grp_lo.sum()), cost)

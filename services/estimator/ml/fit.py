"""ml's fit: latency, the grid's starts, the robust refine in two passes, the covariance and the mirror step
(the pipeline is described in the package docstring). Pure: every value a fit uses is an argument."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from rssiloc.services.estimator.calibration import D0_M
from rssiloc.services.estimator.ml.covariance import cell_size_m, sandwich_cov
from rssiloc.services.estimator.ml.dedup import PLACE_GAP_S
from rssiloc.services.estimator.ml.grid import (
    GRID,
    GRID_MAX_SAMPLES,
    GRID_STARTS,
    START_GRID_MAX_SAMPLES,
    closed_form_grid,
    grid_starts,
)
from rssiloc.services.estimator.ml.latency import best_lag, max_lag_samples, misfit_db, shift
from rssiloc.services.estimator.ml.mirror import AMBIGUITY_CHI2, mirror_fit
from rssiloc.services.estimator.ml.prepare import prepare
from rssiloc.services.estimator.ml.prior import Prior
from rssiloc.services.estimator.ml.problem import Array, Problem
from rssiloc.services.estimator.ml.readings import Readings
from rssiloc.services.estimator.ml.region import Region, posterior_region
from rssiloc.services.estimator.ml.robust import lag1, robust_sigma
from rssiloc.services.estimator.ml.solver import FTOL, huber_lm
from rssiloc.services.estimator.ml.uncertainty import CHI2_2_95, radius_for
from rssiloc.services.runtime.model_constants import COVERAGE_INFLATION

HUBER_K = 1.5  # robust sigmas: the classic 95%-efficient Huber point, outliers (NLOS, pattern nulls) down-weighted
# A fit takes at most this many samples (55 h at 1 Hz): a longer series is fitted as runs of k consecutive samples,
# each one reading (mean dB at the mean position; the attitude of its first). A 10 Hz all-day log's runs span a few
# metres, far inside the shadowing's correlation distance, so little is lost (bench/bench_offline.py
# --thinning-seeds 8: median error 2.64 -> 2.73 m at k = 5), while the fit's time and memory stop growing with N
# (1M samples: 27 s and ~800 MB whole). A run that straddles the sensor's floor or ceiling is no longer censored.
ML_MAX_SAMPLES = 200_000
# Pass 1 refines each of its ~5 starts on a strided subset this large, each scored on every sample: pass 1 only ranks
# the starts and gives pass 2 its start and serial correlation; pass 2 refines on every sample
PASS1_MAX_SAMPLES = 1_000
# ... and to this relative cost change: a ranking needs no more, and the winner is refined again to solver.FTOL
PASS1_FTOL = 1e-6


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
    region: Region | None = None  # the posterior region under correlated shadowing (region.py), when asked for


def place_gap_samples(sample_interval_s: float | None) -> int:
    """dedup.PLACE_GAP_S in samples `sample_interval_s` apart (None or not positive: 1 s apart)."""
    dt = sample_interval_s if sample_interval_s is not None and np.isfinite(sample_interval_s) and \
        sample_interval_s > 0 else 1.0
    return max(1, round(PLACE_GAP_S / dt))


def refine(pb: Problem, start: Array, ftol: float = FTOL) -> tuple[Array, float]:
    """The Huber fit (solver.huber_lm at HUBER_K x pb.scale, analytic Jacobian) from theta `start` (5,), to a
    relative cost change of ftol: (theta, its robust cost)."""
    th, cost, _nfev = huber_lm(pb.residuals, start, HUBER_K * pb.scale, ftol=ftol)
    return th, cost


def _region(pb: Problem, th: Array, r95_local: float, mirror: tuple[Array, float] | None) -> Region | None:
    """The posterior region (region.py) about th, or None where it cannot be computed (too few bins, a factorisation
    that fails on degenerate readings): the estimate then keeps the fit's local region, it is never lost."""
    # the mirror's basin (when the fit found one) is a place the region's coarse grid can miss
    centres = [] if mirror is None else [(float(mirror[0][0]), float(mirror[0][1]))]
    try:
        return posterior_region(pb, th, r95_local, centres)
    except (ValueError, FloatingPointError):  # LinAlgError is a ValueError
        return None


@dataclass(frozen=True)
class FitOptions:
    """How ml fits, beyond the readings and the prior. d0_m: the reference distance of P0, m; estimate_lag:
    self-calibrate the power stream's latency (latency.py) up to MAX_LAG_S; region: also compute the posterior
    region (region.py); place_m: the cell of readings at one place (dedup.merge_places; None: dedup.place_size_m,
    SAME_POSITION_M: exact repeats only); max_samples: a longer series is fitted as runs (ML_MAX_SAMPLES);
    grid_max_samples: the closed-form grids' subset (GRID_MAX_SAMPLES), the start grid's at most
    start_grid_samples (START_GRID_MAX_SAMPLES); pass1_max_samples: PASS1_MAX_SAMPLES."""

    d0_m: float = D0_M
    estimate_lag: bool = True
    region: bool = False
    place_m: float | None = None
    max_samples: int = ML_MAX_SAMPLES
    grid_max_samples: int = GRID_MAX_SAMPLES
    start_grid_samples: int = START_GRID_MAX_SAMPLES
    pass1_max_samples: int = PASS1_MAX_SAMPLES


DEFAULT_OPTIONS = FitOptions()


def ml_estimate(readings: Readings, prior: Prior, options: FitOptions = DEFAULT_OPTIONS,
                starts: list[tuple[float, float]] | None = None) -> MLSolution:
    """Fit (x, y, P0, n, tilt) to one channel's readings (in time order when the latency is estimated), P0 and n
    held by `prior`; starts: extra (x, y) starting points, local m (e.g. the svd solution). Raises ValueError with
    fewer than MIN_SAMPLES distinct airborne positions."""
    o = options
    rd = _usable(readings, o.max_samples)
    gap = place_gap_samples(rd.sample_interval_s)

    def quick_scale(x: Array, y: Array, dz: Array, r: Array) -> float:
        att = None if rd.attitude_rad is None else rd.attitude_rad[: x.size]
        return misfit_db(replace(rd, x_m=x, y_m=y, dz_m=dz, rssi_dbm=r, attitude_rad=att), prior, o.d0_m, gap,
                         o.grid_max_samples)

    lag = (best_lag(rd.x_m, rd.y_m, rd.dz_m, rd.rssi_dbm, quick_scale, max_lag_samples(rd.sample_interval_s))[0]
           if o.estimate_lag else 0)
    x_m, y_m, dz_m, rssi_dbm = shift(rd.x_m, rd.y_m, rd.dz_m, rd.rssi_dbm, lag)
    att = None if rd.attitude_rad is None else rd.attitude_rad[: x_m.size]  # the attitude rides with the positions
    pb0, mg, grp_hi, grp_lo = prepare(replace(rd, x_m=x_m, y_m=y_m, dz_m=dz_m, rssi_dbm=rssi_dbm, attitude_rad=att),
                                      prior, o.d0_m, gap, o.place_m)
    th = _pass1(pb0, starts, o)
    pb, th, cost, phi, e = _pass2(pb0, th)
    cell = cell_size_m(pb, phi)
    mirror = mirror_fit(pb, th, refine, o.grid_max_samples)
    if mirror is not None and mirror[1] < cost:  # the reflection's basin is deeper: the first fit was the wrong side
        (th, cost), mirror = mirror, (th, cost)
    local = _local_region(pb, th, cost, cell, mirror)
    return MLSolution(
        x=float(th[0]), y=float(th[1]), p0_dbm=float(th[2]), d0_m=o.d0_m, n=float(th[3]), cov=local.cov,
        cov_xy=local.cov_xy, radius95_m=local.r95, sigma_db=float(robust_sigma(e)), phi=float(phi),
        n_used=int(mg.x.size), n_censored=int(grp_hi.sum() + grp_lo.sum()), cost=cost, tilt=float(th[4]),
        lag=int(lag), attitude_pattern=pb.axis is not None, ambiguous=local.ambiguous, mirror_x=local.mirror_x,
        mirror_y=local.mirror_y, mirror_chi2=local.mirror_chi2,
        region=_region(pb0, th, local.r95_local, mirror) if o.region else None)


def _usable(rd: Readings, max_samples: int) -> Readings:
    """The finite readings (attitude rows with them), as runs of k when more than max_samples (see
    ML_MAX_SAMPLES), with the interval between the readings kept."""
    x_m, y_m, dz_m, rssi_dbm = (np.asarray(v, dtype=float) for v in (rd.x_m, rd.y_m, rd.dz_m, rd.rssi_dbm))
    ok = np.isfinite(x_m) & np.isfinite(y_m) & np.isfinite(dz_m) & np.isfinite(rssi_dbm)
    x_m, y_m, dz_m, rssi_dbm = x_m[ok], y_m[ok], dz_m[ok], rssi_dbm[ok]
    att = None if rd.attitude_rad is None else np.asarray(rd.attitude_rad, dtype=float).reshape(-1, 3)[ok]
    interval = rd.sample_interval_s
    if x_m.size > max_samples:  # runs of k consecutive samples as one (see ML_MAX_SAMPLES)
        k = -(-x_m.size // max_samples)
        m = x_m.size // k * k
        x_m, y_m, dz_m, rssi_dbm = (v[:m].reshape(-1, k).mean(axis=1) for v in (x_m, y_m, dz_m, rssi_dbm))
        att = None if att is None else att[:m:k]
        interval = None if interval is None else interval * k
    return replace(rd, x_m=x_m, y_m=y_m, dz_m=dz_m, rssi_dbm=rssi_dbm, attitude_rad=att, sample_interval_s=interval)


def _pass1(pb0: Problem, starts: list[tuple[float, float]] | None, o: FitOptions) -> Array:
    """Pass 1: iid residuals; each start (the grid's best, the strongest reading's place, the caller's) refined on
    a strided subset and ranked by the robust scale of its residuals on every sample; the winner refined on every
    sample at its own start's scale. theta (5,)."""
    cands = grid_starts(pb0, GRID, GRID_STARTS, min(o.grid_max_samples, o.start_grid_samples))
    i0 = pb0.ex[int(np.argmax(pb0.r[pb0.ex]))]
    for sx, sy in [(float(pb0.x[i0]), float(pb0.y[i0])), *(starts or [])]:
        if np.isfinite(sx) and np.isfinite(sy):
            p0, n, tilt, _c = closed_form_grid(pb0, np.array([sx]), np.array([sy]), o.grid_max_samples)
            cands.append(np.array([sx, sy, float(np.clip(p0[0], -200, 50)), float(np.clip(n[0], 1.0, 6.0)),
                                   float(np.clip(tilt[0], -3.0, 3.0))]))
    pb1 = pb0.thinned(o.pass1_max_samples)
    best: tuple[Array, float, float] | None = None
    for c in cands:
        s0 = robust_sigma(pb0.predicted(c)[pb0.ex] - pb0.r[pb0.ex])
        th, _cost = refine(pb1.with_scale(s0), c, PASS1_FTOL)
        # compare candidates on one yardstick: the robust scale of their residuals on every sample
        score = robust_sigma(pb0.predicted(th)[pb0.ex] - pb0.r[pb0.ex])
        if best is None or score < best[1]:
            best = (th, score, s0)
    assert best is not None
    th = best[0]
    if pb1 is not pb0:  # the winner on every sample, at its own start's scale (as if refined there from the start)
        th, _cost = refine(pb0.with_scale(best[2]), th)
    return th


def _pass2(pb0: Problem, th: Array) -> tuple[Problem, Array, float, float, Array]:
    """Pass 2: the serial correlation from pass 1's residuals, then the whitened fit at the scale of the whitened
    residuals. (its Problem, theta, robust cost, phi, pass 1's residuals (exact samples))."""
    e = pb0.predicted(th)[pb0.ex] - pb0.r[pb0.ex]
    phi = lag1(e, pb0.step, pb0.step_med)
    pb = pb0.with_phi(phi).with_scale(robust_sigma(e))
    cost = float("nan")
    for _ in range(2):  # the whitened scale depends on the fit; two rounds settle it
        pb = pb.with_scale(robust_sigma(pb.residuals(th)[0][: pb.ex.size]))
        th, cost = refine(pb, th)
    return pb, th, cost, phi, e


@dataclass(frozen=True)
class _Local:
    """The fit's local region: cov (5, 5), cov_xy (2, 2) m^2, r95 (m, both candidates when ambiguous), r95_local
    (the solution's alone), and the mirror when it is a real alternative."""

    cov: Array
    cov_xy: Array
    r95: float
    r95_local: float
    ambiguous: bool = False
    mirror_x: float | None = None
    mirror_y: float | None = None
    mirror_chi2: float | None = None


def _local_region(pb: Problem, th: Array, cost: float, cell: float, mirror: tuple[Array, float] | None) -> _Local:
    """The sandwich covariance about th, widened to hold the mirror's basin when that fits about as well and lies
    outside the solution's own 95% ellipse."""
    f_scale = HUBER_K * pb.scale
    cov = sandwich_cov(pb, th, f_scale, cell) * COVERAGE_INFLATION
    cov_xy = 0.5 * (cov[:2, :2] + cov[:2, :2].T)
    r95 = r95_local = radius_for(cov_xy)
    if mirror is None:
        return _Local(cov, cov_xy, r95, r95_local)
    th_m, cost_m = mirror
    mirror_chi2 = float(2.0 * (cost_m - cost) / pb.scale**2 / COVERAGE_INFLATION)
    dd = th_m[:2] - th[:2]
    distinct = float(dd @ np.linalg.pinv(cov_xy) @ dd) > CHI2_2_95  # outside the 95% ellipse already
    if not (distinct and mirror_chi2 < AMBIGUITY_CHI2):
        return _Local(cov, cov_xy, r95, r95_local, mirror_chi2=mirror_chi2)
    cov_m = sandwich_cov(pb, th_m, f_scale, cell)[:2, :2] * COVERAGE_INFLATION
    cov_m = 0.5 * (cov_m + cov_m.T)
    # either point may be the truth: the second moment about the reported one of an even mixture of both
    cov_xy = 0.5 * (cov_xy + cov_m + np.outer(dd, dd))
    cov[:2, :2] = cov_xy
    # the circle about the solution that holds the mirror's own 95% circle (and, being larger, its own)
    r95 = max(r95, float(np.hypot(*dd)) + radius_for(cov_m))
    return _Local(cov, cov_xy, r95, r95_local, True, float(th_m[0]), float(th_m[1]), mirror_chi2)

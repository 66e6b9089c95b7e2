"""From raw samples to ml's Problem: airborne samples only (segments.py), readings at the sensor's limits flagged as
censored (censoring.py), repeated positions merged (dedup.py), the receive dipole's axis from the attitude
(antenna.py) and the prior for the pattern term that follows from it (prior.pattern_prior)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from rssiloc.services.estimator.ml.antenna import body_z_ned
from rssiloc.services.estimator.ml.censoring import censored_flags, detect_limits
from rssiloc.services.estimator.ml.dedup import PLACE_GAP_S, Merged, merge_places, place_size_m
from rssiloc.services.estimator.ml.prior import Prior, pattern_prior
from rssiloc.services.estimator.ml.problem import Array, Axis, Problem, make_problem
from rssiloc.services.estimator.ml.readings import Readings
from rssiloc.services.estimator.ml.segments import airborne_mask

MIN_SAMPLES = 8
MIN_ATTITUDE_FRAC = 0.5  # fewer samples with an attitude than this: the elevation-only term


def dipole_axis(att: Array | None) -> Axis | None:
    """The dipole axis per sample from (N, 3) roll, pitch, yaw rad (NaN rows: level flight), or None when fewer
    than MIN_ATTITUDE_FRAC of the samples have an attitude."""
    if att is None or att.shape[0] == 0:
        return None
    known = np.all(np.isfinite(att), axis=1)
    if known.mean() < MIN_ATTITUDE_FRAC:
        return None
    a = np.where(known[:, None], att, 0.0)
    return body_z_ned(a[:, 0], a[:, 1], a[:, 2])


def prepare(rd: Readings, prior: Prior, d0_m: float, gap_samples: int = int(PLACE_GAP_S),
            place_m: float | None = None) -> tuple[Problem, Merged, npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """Airborne readings, censoring, readings at one place merged (dedup.merge_places: cells of `place_m`, None:
    dedup.place_size_m of the uncensored readings; a visit ends after `gap_samples` samples away) -> the fit's
    problem (and the merge and censored groups). ValueError with fewer than MIN_SAMPLES distinct airborne positions
    or uncensored readings."""
    x_m, y_m, dz_m, rssi_dbm, att = rd.x_m, rd.y_m, rd.dz_m, rd.rssi_dbm, rd.attitude_rad
    air = airborne_mask(dz_m)
    x_m, y_m, dz_m, rssi_dbm = x_m[air], y_m[air], dz_m[air], rssi_dbm[air]
    att = None if att is None else att[air]
    limits = detect_limits(rssi_dbm, rd.ceiling_dbm, rd.floor_dbm)
    at_hi, at_lo = censored_flags(rssi_dbm, limits)
    if place_m is None:
        exact = ~(at_hi | at_lo)
        place_m = place_size_m(rssi_dbm[exact], dz_m[exact], prior.n + 2.0 * prior.n_sd)
    mg = merge_places(x_m, y_m, dz_m, rssi_dbm, at_hi | at_lo, place_m, gap_samples)
    if mg.x.size < MIN_SAMPLES:
        raise ValueError(f"need at least {MIN_SAMPLES} distinct airborne positions, got {mg.x.size}")
    # a group mostly at a limit is censored at that limit; its mean (pulled by the limit) is not a reading
    grp_hi = np.zeros(mg.x.size, dtype=bool)
    grp_lo = np.zeros(mg.x.size, dtype=bool)
    if limits.ceiling_dbm is not None:
        grp_hi = (mg.censored_frac >= 0.5) & (mg.rssi_dbm >= 0.5 * (limits.ceiling_dbm + float(np.median(mg.rssi_dbm))))
    if limits.floor_dbm is not None:
        grp_lo = (mg.censored_frac >= 0.5) & ~grp_hi
    axis = dipole_axis(None if att is None else att[mg.first])
    merged = Readings(mg.x, mg.y, mg.dz, mg.rssi_dbm, ceiling_dbm=limits.ceiling_dbm, floor_dbm=limits.floor_dbm)
    pb = make_problem(merged, grp_hi, grp_lo, d0_m, pattern_prior(prior, axis is not None), axis)
    if pb.ex.size < MIN_SAMPLES:
        raise ValueError("too few uncensored readings")
    return pb, mg, grp_hi, grp_lo

"""An RSSI log kept on another device's clock, paired with a flight log's track: each reading placed where the track
was at the reading's time plus the clock offset, the offset estimated from the readings themselves. Pure.

A reading placed at the wrong time moves along the track, and a survey's legs move it opposite ways, so the readings
fit the path-loss model best at the true offset. On the channel with most readings, a coarse scan over
+-max_offset_s scores each candidate with ml's pairing yardstick (ml/latency.misfit_db); its best few are refined by
ml's own robust cost. A reading outside the track, or between positions more than MAX_GAP_S apart, has no position:
counted.
Offset convention: track time = reading time + offset_s (positive: the RSSI device's clock is behind).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rssiloc.services.estimator.calibration import D0_M
from rssiloc.services.estimator.ml.fit import FitOptions, ml_estimate
from rssiloc.services.estimator.ml.latency import misfit_db
from rssiloc.services.estimator.ml.prior import weak_prior
from rssiloc.services.estimator.ml.readings import Readings
from rssiloc.services.offline.rssi_logs import RssiLog
from rssiloc.services.offline.tracks import Track
from rssiloc.services.runtime.geo.frame import LocalFrame
from rssiloc.services.runtime.mavlink.attitude_track import MAX_GAP_S as ATTITUDE_MAX_GAP_S

Array = npt.NDArray[np.float64]
MAX_GAP_S = 2.0  # positions further apart than this leave the readings between them without one (a logging gap)
COARSE_STEP_S = 1.0  # rtl_power stamps to the second
COARSE_PICKS = 3  # the coarse scan's best distinct offsets refined ...
FINE_SPAN_S = 5.0  # ... each over +- this ...
FINE_STEP_S = 0.25  # ... in these steps, by ml's own robust cost
MIN_COVER = 0.5  # an offset that puts fewer of the readings on the track than this is not a candidate
SCORE_READINGS = 2_000  # readings scored per candidate (evenly spaced): misfit_db ranks on as many
MIN_READINGS = 10  # as `rssiloc estimate`: fewer cannot be fitted


@dataclass(frozen=True)
class OffsetFit:
    """offset_s: track time minus reading time (s); cost and zero_cost: ml's robust cost per reading at it and at
    offset 0; channel scored; offsets_s and misfits_db (K,) the coarse scan (misfit_db, dB)."""

    offset_s: float
    cost: float
    zero_cost: float
    channel: int
    offsets_s: Array
    misfits_db: Array


@dataclass(frozen=True)
class Joined:
    """The readings with a position, in the estimator's CSV's columns: t_s (M,) on the track's clock, lat, lon
    deg, rel_alt_m above home, channel, rssi_db, attitude_deg (M, 3) (NaN rows: none); rejected by reason."""

    t_s: Array
    lat: Array
    lon: Array
    rel_alt_m: Array
    channel: npt.NDArray[np.int64]
    rssi_db: Array
    attitude_deg: Array
    rejected: Counter[str]


def _bracket(times: Array, t: Array, max_gap_s: float) -> tuple[npt.NDArray[np.intp], Array, npt.NDArray[np.bool_]]:
    """For each t (M,): the index i0 of the sample at or before it, the weight of i0 + 1, and whether t is a sample's
    time or lies between two samples at most max_gap_s apart."""
    if times.size < 2:
        return np.zeros(t.size, dtype=np.intp), np.zeros(t.size), np.zeros(t.size, dtype=bool)
    i1 = np.clip(np.searchsorted(times, t, side="right"), 1, times.size - 1)
    i0 = i1 - 1
    gap = times[i1] - times[i0]
    ok = (t >= times[0]) & (t <= times[-1]) & ((gap <= max_gap_s) | (t == times[i0]) | (t == times[i1]))
    return i0, np.clip((t - times[i0]) / np.where(gap > 0, gap, 1.0), 0.0, 1.0), ok


def _lerp(v: Array, i0: npt.NDArray[np.intp], w: Array) -> Array:
    return np.asarray(v[i0] + w * (v[np.minimum(i0 + 1, v.size - 1)] - v[i0]), dtype=float)


def attitude_at(track: Track, t: Array) -> Array:
    """(M, 3) roll, pitch, yaw degrees at t (M,), NaN rows where no two frames at most the live rule's gap apart
    bracket it; yaw interpolated the short way round, in [0, 360)."""
    out = np.full((t.size, 3), np.nan)
    i0, w, ok = _bracket(track.att_t_s, t, ATTITUDE_MAX_GAP_S)
    if not ok.any():
        return out
    a = track.attitude_deg
    yaw = np.degrees(np.unwrap(np.radians(a[:, 2])))
    out[ok, 0] = _lerp(a[:, 0], i0[ok], w[ok])
    out[ok, 1] = _lerp(a[:, 1], i0[ok], w[ok])
    out[ok, 2] = np.mod(_lerp(yaw, i0[ok], w[ok]), 360.0)
    return out


def join(track: Track, log: RssiLog, offset_s: float) -> Joined:
    """Each reading at its time + offset_s on the track; those the track cannot place are counted `no_position`."""
    t = log.t_s + offset_s
    i0, w, ok = _bracket(track.t_s, t, MAX_GAP_S)
    rejected = Counter(log.rejected)
    if (~ok).any():
        rejected["no_position"] += int((~ok).sum())
    i0, w = i0[ok], w[ok]
    return Joined(t[ok], _lerp(track.lat, i0, w), _lerp(track.lon, i0, w), _lerp(track.rel_alt_m, i0, w),
                  log.channel[ok], log.rssi_db[ok], attitude_at(track, t[ok]), rejected)


def fit_offset(track: Track, log: RssiLog, max_offset_s: float) -> OffsetFit:
    """The clock offset in [-max_offset_s, max_offset_s] that fits the readings best (see the module docstring).
    ValueError when no channel has MIN_READINGS readings on the track at any candidate."""
    counts = Counter(log.channel.tolist())
    if not counts:
        raise ValueError("the RSSI log has no readings")
    channel = max(counts, key=lambda c: (counts[c], -c))
    sel = np.flatnonzero(log.channel == channel)
    sel = sel[np.unique(np.linspace(0, sel.size - 1, min(sel.size, SCORE_READINGS)).round().astype(int))]
    t_r, r = log.t_s[sel], log.rssi_db[sel]
    frame = LocalFrame.centred_on(track.lat, track.lon)
    tx, ty = frame.to_local(track.lat, track.lon)
    prior = weak_prior()

    def placed(offset: float) -> Readings | None:
        i0, w, ok = _bracket(track.t_s, t_r + offset, MAX_GAP_S)
        if ok.sum() < max(MIN_READINGS, MIN_COVER * t_r.size):
            return None
        i0, w = i0[ok], w[ok]
        att = attitude_at(track, t_r[ok] + offset)
        return Readings(_lerp(tx, i0, w), _lerp(ty, i0, w), _lerp(track.rel_alt_m, i0, w), r[ok],
                        np.radians(att) if np.isfinite(att).any() else None)

    def coarse_misfit(offset: float) -> float:
        p = placed(offset)
        return float("inf") if p is None else misfit_db(p, prior, D0_M)

    def fit_cost(offset: float) -> float:
        p = placed(offset)
        if p is None:
            return float("inf")
        try:
            sol = ml_estimate(p, prior, FitOptions(d0_m=D0_M, estimate_lag=False))
        except ValueError:
            return float("inf")
        return float(sol.cost / p.x_m.size)

    coarse = np.unique(np.concatenate((np.arange(-max_offset_s, max_offset_s + COARSE_STEP_S / 2, COARSE_STEP_S),
                                       [0.0])))
    misfits = np.array([coarse_misfit(float(o)) for o in coarse])
    if not np.isfinite(misfits).any():
        raise ValueError(f"no clock offset within +-{max_offset_s:g} s puts {MIN_READINGS} readings of channel "
                         f"{channel} on the track (the logs do not overlap in time)")
    # the coarse yardstick has side minima (a survey's legs repeat): the best few, each refined by ml's own fit
    picks: list[float] = []
    for k in np.argsort(misfits):
        if len(picks) == COARSE_PICKS or not np.isfinite(misfits[k]):
            break
        if all(abs(coarse[k] - o) > 2 * FINE_SPAN_S for o in picks):
            picks.append(float(coarse[k]))
    fine = np.concatenate([o + np.arange(-FINE_SPAN_S, FINE_SPAN_S + FINE_STEP_S / 2, FINE_STEP_S) for o in picks])
    costs = np.array([fit_cost(float(o)) for o in fine])
    k = int(np.argmin(costs))
    return OffsetFit(float(round(fine[k], 3)), float(costs[k]), fit_cost(0.0), int(channel), coarse, misfits)

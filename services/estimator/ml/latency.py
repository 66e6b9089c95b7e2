"""The power stream's latency behind the position stream, in samples, estimated from the readings themselves.

A receiver's power report and the autopilot's position are logged by different processes: on the four AERPAW runs
the power lags the position by ~5 s (~150 samples at 30 Hz). Paired as logged, every reading is placed where the
UAV was 5 s earlier: along a straight leg that moves the transmitter along the leg, and a loiter far from the
transmitter (run51) no longer pins its range (46 m error instead of 10-20 m). The lag is self-calibrated like P0:
each candidate shift is scored by the robust residual scale of the best point of a coarse closed-form grid
(score_fn), and a non-zero lag must beat no lag by MIN_GAIN, so a stream without latency (the simulator) keeps 0.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from rssiloc.services.estimator.ml.dedup import SAME_POSITION_M
from rssiloc.services.estimator.ml.grid import GRID_MAX_SAMPLES, LAG_GRID, LAG_MAX_SAMPLES, grid_starts, local_scale
from rssiloc.services.estimator.ml.prepare import prepare
from rssiloc.services.estimator.ml.prior import Prior
from rssiloc.services.estimator.ml.readings import Readings

Array = npt.NDArray[np.float64]
LAG_CANDIDATES = tuple(range(0, 301, 30))  # samples: 0-10 s at 30 Hz
MAX_LAG_S = 10.0  # no receiver-to-logger latency beyond this is plausible: at 1 Hz no candidate fits, no search
MIN_GAIN = 0.25  # a shifted pairing must cut the robust residual scale by 25% (AERPAW: 30-56%); on the simulator a
# 10% bar let sampling noise pick lags and the 95% region lost coverage (gtu-flight 0.38)
MIN_LEFT = 0.8  # a shift may not drop more than 20% of the readings


def shift(x: Array, y: Array, dz: Array, r: Array, lag: int) -> tuple[Array, Array, Array, Array]:
    """Pair reading i + lag with position i: arrays (N,) -> (N - lag,)."""
    if lag <= 0:
        return x, y, dz, r
    return x[:-lag], y[:-lag], dz[:-lag], r[lag:]


def max_lag_samples(sample_interval_s: float | None) -> int:
    """The largest candidate lag worth trying for readings `sample_interval_s` apart (None: unknown, try all)."""
    if sample_interval_s is None or not np.isfinite(sample_interval_s) or sample_interval_s <= 0:
        return LAG_CANDIDATES[-1]
    return int(MAX_LAG_S / sample_interval_s)


def best_lag(x: Array, y: Array, dz: Array, r: Array,
             score_fn: Callable[[Array, Array, Array, Array], float],
             max_lag: int = LAG_CANDIDATES[-1]) -> tuple[int, float, float]:
    """(lag in samples, its score, the score at lag 0). Inputs (N,) in time order; score_fn gives the robust
    residual scale (dB) of a quick fit, or inf when it cannot fit. Lags above `max_lag` samples are not tried."""
    candidates = [lag for lag in LAG_CANDIDATES[1:] if lag <= max_lag]
    if not candidates:
        return 0, 0.0, 0.0
    base = score_fn(x, y, dz, r)
    best, best_score = 0, base
    for lag in candidates:
        if x.size - lag < MIN_LEFT * x.size:
            break
        s = score_fn(*shift(x, y, dz, r, lag))
        if s < best_score:
            best, best_score = lag, s
    if not best_score < (1.0 - MIN_GAIN) * base:
        return 0, base, base
    return best, best_score, base


def misfit_db(rd: Readings, prior: Prior, d0_m: float, gap: int = 1, max_samples: int = GRID_MAX_SAMPLES) -> float:
    """How badly the readings fit where they are paired (each rssi with its position, as given): the robust
    residual scale (dB) at the best point of a coarse closed-form grid (LAG_GRID), refined locally; inf when they
    cannot be fitted. Scores a pairing (a lag here, a clock offset in offline/join.py); readings merged at exact
    repeats only, since a pairing lives in the fine timing along the track."""
    try:
        q = prepare(rd, prior, d0_m, gap, SAME_POSITION_M)[0]
    except ValueError:
        return float("inf")
    cap = min(max_samples, LAG_MAX_SAMPLES)
    st = grid_starts(q, LAG_GRID, 1, cap)
    return local_scale(q, st[0], cap) if st else float("inf")

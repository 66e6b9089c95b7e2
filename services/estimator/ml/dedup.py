"""Merge samples taken at the same position: a 30 Hz receiver logging against a ~3 Hz GPS repeats each fix ~10x.

The repeats see the same shadowing (it is a function of position), so counting them as independent evidence
would shrink every covariance by ~sqrt(10) without adding information; their mean in dB keeps the fast-fading
averaging and counts once. Positions equal to 1 cm (after projection) are the same fix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
SAME_POSITION_M = 0.01  # below GPS resolution: a repeated fix, not a new one


@dataclass(frozen=True)
class Merged:
    """Arrays (M,) in first-seen order: x, y, dz metres, rssi_dbm (mean of the group, dB), count (samples per
    group), censored_frac (fraction of the group's samples flagged censored), first (index of each group's first
    sample in the input, so per-sample extras such as the attitude can follow)."""

    x: Array
    y: Array
    dz: Array
    rssi_dbm: Array
    count: npt.NDArray[np.int64]
    censored_frac: Array
    first: npt.NDArray[np.int64]


def merge_repeated(x_m: Array, y_m: Array, dz_m: Array, rssi_dbm: Array,
                   censored: npt.NDArray[np.bool_] | None = None) -> Merged:
    """Group samples (N,) by position (x, y, dz rounded to 1 cm); O(N log N). Groups keep the order of their first
    sample (the flight's order, which the serial-correlation model uses). `censored` (N,) flags saturated readings."""
    cens = np.zeros(x_m.size, dtype=bool) if censored is None else np.asarray(censored, dtype=bool)
    if x_m.size == 0:
        z = np.zeros(0)
        return Merged(z, z, z, z, np.zeros(0, dtype=np.int64), z, np.zeros(0, dtype=np.int64))
    keys = np.round(np.column_stack((x_m, y_m, dz_m)) / SAME_POSITION_M).astype(np.int64)
    _u, first, inverse, _count = np.unique(keys, axis=0, return_index=True, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(first, kind="stable")  # group ids in first-seen order
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    g = rank[inverse]
    m = order.size
    cnt = np.bincount(g, minlength=m)
    mean = np.bincount(g, weights=rssi_dbm, minlength=m) / cnt
    cfrac = np.bincount(g, weights=cens.astype(float), minlength=m) / cnt
    idx = first[order]
    return Merged(x_m[idx].copy(), y_m[idx].copy(), dz_m[idx].copy(), mean, cnt.astype(np.int64), cfrac,
                  idx.astype(np.int64))

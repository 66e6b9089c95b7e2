"""Robust statistics of ml's residuals: the MAD scale and the serial (lag-1) correlation along the flight."""

from __future__ import annotations

import numpy as np

from rssiloc.services.estimator.ml.problem import PHI_MAX, Array


def robust_sigma(e: Array) -> float:
    """1.4826 MAD of e (dB), floored at 0.1 dB."""
    return max(1.4826 * float(np.median(np.abs(e - np.median(e)))), 0.1)


def lag1(e: Array, step: Array, step_med: float) -> float:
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

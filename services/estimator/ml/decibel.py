"""Decibels of arrays at their own precision: 10 log10 through the natural logarithm, because NumPy vectorises log
and not log10 in float32 (a grid's (B, G) pairs: 0.4 ms against 1.5 ms for 233,000, and 2.1 ms in float64)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

LN10 = float(np.log(10.0))
TEN_OVER_LN10 = 10.0 / LN10  # dB per unit of ln(power ratio)


def ten_log10(x: npt.NDArray[np.floating]) -> npt.NDArray[np.floating]:
    """10 log10(x) elementwise, in x's dtype (float32 stays float32)."""
    out = np.log(x)
    out *= TEN_OVER_LN10
    return out

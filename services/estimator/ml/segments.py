"""Keep the airborne part of a flight: take-off, landing and taxi readings are on the ground.

On the ground the receiver sits in the clutter and the ground reflection: the log-distance model fitted aloft does
not hold there (on the AERPAW runs the rover reads 10-20 dB off the airborne fit), and a minute of ground samples
at one spot would dominate the fit. A sample is airborne when its height above the transmitter is at least
MIN_ALT_FRACTION of the median height of the flight (heights above MIN_AIRBORNE_M).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
MIN_AIRBORNE_M = 5.0  # below this the aircraft is on the ground or just lifting off
MIN_ALT_FRACTION = 0.5  # climbs and descents below half the survey height are take-off and landing
MIN_KEEP = 10  # fewer airborne samples than this: keep everything (better some fit than none)


def airborne_mask(dz_m: Array) -> npt.NDArray[np.bool_]:
    """(N,) bool: samples at survey height. dz (N,) m, height above the transmitter."""
    high = dz_m[dz_m > MIN_AIRBORNE_M]
    if high.size < MIN_KEEP:
        return np.ones(dz_m.size, dtype=bool)
    keep = dz_m >= MIN_ALT_FRACTION * float(np.median(high))
    return keep if int(keep.sum()) >= MIN_KEEP else np.ones(dz_m.size, dtype=bool)

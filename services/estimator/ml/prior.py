"""ml's priors on P0, n and the receive-antenna pattern term: a calibration's values, or a weak prior."""

from __future__ import annotations

from dataclasses import dataclass, replace

TILT_SD = 1.0  # two stacked half-wave dipoles: cos^2 each, so tilt ~ 1-2 is physical, > 3 is not
# With attitude: tilt scales the body-z dipole's gain (1 = the pattern as modelled). The prior lets the data
# scale it (another antenna, the airframe's shadow) without letting a few samples switch it off.
ATT_GAIN_SD = 0.5


@dataclass(frozen=True)
class Prior:
    """Gaussian priors on P0 (dBm at d0), n and the elevation-pattern exponent `tilt`; sd in dB and unitless."""

    p0_dbm: float
    p0_sd_db: float
    n: float
    n_sd: float
    tilt: float = 0.0
    tilt_sd: float = TILT_SD


def weak_prior(n_prior: float = 2.0, p0_guess_dbm: float = -60.0) -> Prior:
    """No calibration: P0 practically free (100 dB sd), n near n_prior (sd 0.5 spans open field to suburb)."""
    return Prior(p0_guess_dbm, 100.0, n_prior, 0.5)


def pattern_prior(prior: Prior, attitude_pattern: bool) -> Prior:
    """The prior a fit uses: with the attitude's dipole pattern its term is the dipole as mounted (tilt near 1,
    scaled by the data); without, the caller's (the elevation-only term, near 0 unless the data ask)."""
    return replace(prior, tilt=1.0, tilt_sd=ATT_GAIN_SD) if attitude_pattern else prior

"""Maximum-likelihood position, P0 and n in the dB domain, robust, with an honest covariance ("ml").

Model (the seed's eq. 2 with slant range): rssi_i = P0 - 10 n log10(d_i / d0) + e_i, d_i the 3-D distance from
sample i to the transmitter (x, y) at a known height. The unknowns theta = (x, y, P0, n); P0 and n have Gaussian
priors (a calibration's values when there is one, else a weak prior), so the fit self-calibrates when
calibration is absent or stale.

Pipeline (each step is its own module):
0. the power stream's latency behind the positions, self-calibrated (latency.py); a receive-antenna term joins the
   model, linear like P0 and n: with the aircraft's attitude on the samples, tilt * G_dipole(attitude, direction)
   (antenna.py; a prior holds tilt near 1, the dipole as mounted), else the elevation-only tilt * 10 log10(cos^2 el)
   (a prior holds it near 0 unless the data ask);
1. airborne samples only (segments.py); readings at the sensor's limits flagged as censored (censoring.py);
2. readings at one place merged into one effective reading (dedup.py): readings there share one shadowing value, so
   a hover's hundreds of readings (or a 30 Hz log's repeats of a 3 Hz GPS fix) are not hundreds of times the
   evidence; a place is a visit to a cell no wider than the model is flat over against the reading noise (<= 5 m);
3. start: a coarse grid over the survey (and beyond it: the transmitter can be outside) where, for each grid
   point, P0 and n are solved in closed form (the model is linear in them); the best grid points, the strongest
   reading's position and any caller start (svd) are refined (for speed: the grid ranks on a strided subset of
   START_GRID_MAX_SAMPLES, each start is refined on one of PASS1_MAX_SAMPLES and scored on every sample, and only
   the winner is refined on every sample);
4. refine: a Levenberg-Marquardt Huber fit (solver.py; HUBER_K robust sigmas, analytic Jacobian) on residuals
   pre-whitened along the flight: shadowing is spatially correlated (exp(-d/D)), so consecutive readings are an
   AR(1) chain with phi_i = phi^(step_i / median step), phi the lag-1 autocorrelation of a first fit's residuals;
5. covariance: the sandwich H^-1 S H^-1 of the whitened, Huber-weighted scores, S summed over spatial cells a
   few correlation distances wide, so correlation left after whitening (crossings, revisits) still counts; then
   x COVERAGE_INFLATION (measured in
   bench/bench_accuracy.py on >= 200 simulated runs); the 2x2 position block in m^2 and its 95% circle radius;
6. mirror: samples on (or near) a line read the same from a point and its reflection across the line, so the fit
   is refined again from the solution's reflection across the samples' principal line; when that fit is a distinct
   point (outside the first's 95% ellipse) whose cost is within AMBIGUITY_CHI2 (deflated like the covariance) the
   solution is `ambiguous`: the mirror is reported, and the covariance and the 95% circle are widened to hold both.
Pure numpy/scipy; the caller gives local metres. One concept per module: prior (the priors), problem (the data
of one fit, immutable), prepare (steps 1-2), grid (step 3), robust (scale, serial correlation), solver (step 4's
minimiser), fit (steps 0, 4 and
the whole pipeline: ml_estimate), covariance (step 5), mirror (step 6); latency, segments, censoring, dedup,
antenna and uncertainty are the helpers. `from rssiloc.services.estimator.ml import ml_estimate, Readings,
FitOptions, MLSolution, Prior, weak_prior` is the interface.
"""

from __future__ import annotations

from rssiloc.services.estimator.ml.covariance import COVERAGE_INFLATION
from rssiloc.services.estimator.ml.fit import (
           DEFAULT_OPTIONS,
           HUBER_K,
           ML_MAX_SAMPLES,
           FitOptions,
           MLSolution,
           ml_estimate,
)
from rssiloc.services.estimator.ml.grid import GRID_MAX_SAMPLES
from rssiloc.services.estimator.ml.mirror import AMBIGUITY_CHI2, principal_line, reflect
from rssiloc.services.estimator.ml.prepare import MIN_SAMPLES
from rssiloc.services.estimator.ml.prior import Prior, pattern_prior, weak_prior
from rssiloc.services.estimator.ml.readings import Readings

__all__ = ["AMBIGUITY_CHI2", "COVERAGE_INFLATION", "DEFAULT_OPTIONS", "GRID_MAX_SAMPLES", "HUBER_K", "MIN_SAMPLES",
           "ML_MAX_SAMPLES", "FitOptions", "MLSolution", "Prior", "Readings", "ml_estimate", "pattern_prior",
           "principal_line", "reflect", "weak_prior"]

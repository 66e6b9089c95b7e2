"""Maximum-likelihood position, P0 and n in the dB domain, robust, with an honest covariance ("ml").

`ml_estimate(Readings(...), prior, FitOptions(...))` is the interface; each step of the fit is its own module, and
docs/ARCHITECTURE.md ("ml, step by step") walks through them in order.
"""

from __future__ import annotations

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
from rssiloc.services.runtime.model_constants import COVERAGE_INFLATION

__all__ = ["AMBIGUITY_CHI2", "COVERAGE_INFLATION", "DEFAULT_OPTIONS", "GRID_MAX_SAMPLES", "HUBER_K", "MIN_SAMPLES",
           "ML_MAX_SAMPLES", "FitOptions", "MLSolution", "Prior", "Readings", "ml_estimate", "pattern_prior",
           "principal_line", "reflect", "weak_prior"]

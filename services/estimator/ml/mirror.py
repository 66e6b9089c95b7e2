"""The mirror ambiguity: samples on (or near) a line read the same from a point and its reflection across the line,
so the fit is refined again from the solution's reflection across the samples' principal line (fit.ml_estimate
decides, with AMBIGUITY_CHI2, whether the reflection is a second answer)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rssiloc.services.estimator.ml.grid import closed_form_grid
from rssiloc.services.estimator.ml.problem import Array, Problem
from rssiloc.services.runtime.model_constants import COVERAGE_INFLATION

# -2 log likelihood ratio (deflated by COVERAGE_INFLATION, as the covariance is inflated) below which the mirror is a
# candidate: at 5.9 the mirror's posterior odds are exp(-5.9 / 2) = 5%, so a 95% region must hold it
AMBIGUITY_CHI2 = 5.9
MIRROR_SCREEN_CHI2 = 50 * AMBIGUITY_CHI2  # the reflection's un-refined closed-form cost beyond this: not refined


def principal_line(x: Array, y: Array) -> tuple[Array, Array]:
    """The samples' (N,) m principal line: its centroid (2,) and unit direction (2,) (the first singular vector)."""
    c = np.array([x.mean(), y.mean()])
    _u, _s, vt = np.linalg.svd(np.column_stack((x - c[0], y - c[1])), full_matrices=False)
    return c, vt[0]


def reflect(px: float, py: float, centre: Array, direction: Array) -> tuple[float, float]:
    """(px, py) reflected across the line through `centre` along unit `direction`, m."""
    v = np.array([px, py]) - centre
    m = centre + 2.0 * (v @ direction) * direction - v
    return float(m[0]), float(m[1])


def mirror_fit(pb: Problem, th: Array, refine: Callable[[Problem, Array], tuple[Array, float]],
               grid_max_samples: int) -> tuple[Array, float] | None:
    """The fit refined (by `refine`) from th's reflection across the exact samples' principal line: (theta, cost),
    or None when the reflection is within a metre of th (it sits on the line: no other side) or is hopeless."""
    c, u = principal_line(pb.x[pb.ex], pb.y[pb.ex])
    mx, my = reflect(float(th[0]), float(th[1]), c, u)
    if np.hypot(mx - th[0], my - th[1]) < 1.0 or not (np.isfinite(mx) and np.isfinite(my)):
        return None
    # screen first with the closed-form (P0, n, tilt) at both points, O(N): on a survey that covers both sides the
    # reflection is hopeless by orders of magnitude, and the refine it saves is ~20% of the whole fit
    cost = closed_form_grid(pb, np.array([th[0], mx]), np.array([th[1], my]), grid_max_samples)[3]
    if (cost[1] - cost[0]) / pb.scale**2 / COVERAGE_INFLATION > MIRROR_SCREEN_CHI2:
        return None
    return refine(pb, np.array([mx, my, *th[2:]]))

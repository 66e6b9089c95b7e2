"""The estimator's model constants that other services need too (the planner predicts what ml will report): one
home, so that the planner cannot drift from the estimator it plans for."""

from __future__ import annotations

D0_M = 100.0  # the reference distance of P0, m: the paper's
# ml's covariance inflation, a variance factor: bench_accuracy, 8 seeds x 3 scenarios needed 2.3-4.7 (see
# docs/results.md)
COVERAGE_INFLATION = 3.2

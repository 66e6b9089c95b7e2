"""Linear multilateration solved by SVD (the seed's eqs. 5-7).

Each reference node i at (x_i, y_i) with horizontal range r_i gives (x - x_i)^2 + (y - y_i)^2 = r_i^2, i.e. the row
    [1, -2 x_i, -2 y_i] . [x^2 + y^2, x, y]^T = r_i^2 - x_i^2 - y_i^2
(the paper prints +2 y_i: a sign typo; with it the y estimate is mirrored). The system is solved in the least-squares
sense by the SVD pseudo-inverse; the iteration error is ||A theta - b|| in m^2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class LinearSolution:
    """A multilateration result in the local frame: x, y metres; residual = ||A theta - b||, m^2; rank of A."""

    x: float
    y: float
    residual: float
    n_nodes: int
    rank: int


def build_system(x_m: Array, y_m: Array, r2_m2: Array) -> tuple[Array, Array]:
    """A (M, 3) and b (M,) from node positions x, y (M,) metres and squared horizontal ranges r2 (M,) m^2."""
    a = np.column_stack((np.ones_like(x_m), -2.0 * x_m, -2.0 * y_m))
    b = r2_m2 - x_m * x_m - y_m * y_m
    return a, b


def solve(x_m: npt.ArrayLike, y_m: npt.ArrayLike, r2_m2: npt.ArrayLike) -> LinearSolution:
    """Least-squares multilateration of M >= 3 nodes by SVD.

    x_m, y_m: (M,) node positions in a local metric frame, metres; r2_m2: (M,) squared horizontal ranges, m^2.
    Coordinates are shifted to the nodes' centroid before solving (the solution is shift-invariant, the conditioning
    of [1, x, y] is not). Raises ValueError for fewer than 3 nodes.
    """
    x = np.asarray(x_m, dtype=float)
    y = np.asarray(y_m, dtype=float)
    r2 = np.asarray(r2_m2, dtype=float)
    m = x.size
    if m < 3:
        raise ValueError(f"multilateration needs at least 3 nodes, got {m}")
    cx, cy = float(x.mean()), float(y.mean())
    a, b = build_system(x - cx, y - cy, r2)
    u, s, vt = np.linalg.svd(a, full_matrices=False)
    tol = s.max() * max(a.shape) * np.finfo(float).eps
    keep = s > tol
    theta = vt[keep].T @ ((u[:, keep].T @ b) / s[keep])
    residual = float(np.linalg.norm(a @ theta - b))
    return LinearSolution(float(theta[1]) + cx, float(theta[2]) + cy, residual, m, int(keep.sum()))

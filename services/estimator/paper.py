"""The seed's method (section III), as written, with its ambiguous points made parameters.

Entry: `paper_iteration(...)` (one iteration), `PaperTrack.add` (the best so far); the choices are `PaperParams`.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from rssiloc.services.estimator.multilateration import solve
from rssiloc.services.estimator.pathloss import PathLoss, horizontal_range_sq, rssi_to_distance

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PaperParams:
    """m_a: metres per cluster (130 simulation, 50 real flights); every: samples per iteration; r_thresh: None = the
    iteration number; min_nodes, error_norm, k_rounding: see the module docstring; seed, n_init: K-means."""

    m_a: float = 130.0
    every: int = 50
    r_thresh: int | None = None
    min_nodes: int = 4
    error_norm: str = "raw"
    k_rounding: str = "round"
    seed: int = 0
    n_init: int = 1
    min_spread_ratio: float = 0.05

    def __post_init__(self) -> None:
        if self.error_norm not in ("raw", "rms"):
            raise ValueError(f"error_norm must be raw or rms, not {self.error_norm!r}")
        if self.k_rounding not in ("round", "floor", "ceil"):
            raise ValueError(f"k_rounding must be round, floor or ceil, not {self.k_rounding!r}")
        if self.m_a <= 0 or self.every < 1 or self.min_nodes < 3:
            raise ValueError("need m_a > 0, every >= 1, min_nodes >= 3")


@dataclass(frozen=True)
class Iteration:
    """One iteration: local x, y m of its solution, its error (see error_norm), nodes kept, K, samples used."""

    iteration: int
    x: float
    y: float
    error: float
    n_nodes: int
    k: int
    n_samples: int
    node_index: npt.NDArray[np.intp] = field(repr=False)


def n_clusters(dmax_m: float, n_samples: int, params: PaperParams) -> int:
    kappa = dmax_m / params.m_a
    if params.k_rounding == "floor":
        k = int(np.floor(kappa))
    elif params.k_rounding == "ceil":
        k = int(np.ceil(kappa))
    else:
        k = int(np.round(kappa))
    return min(max(k, 1), n_samples)


def cluster_labels(x_m: Array, y_m: Array, k: int, seed: int, n_init: int = 1) -> npt.NDArray[np.intp]:
    """K-means labels (N,) in 0..k-1 of positions x, y (N,) local metres (k-means++, seeded: deterministic)."""
    if k == 1:
        return np.zeros(x_m.size, dtype=np.intp)
    # imported here: scikit-learn takes 0.8 s to import, and every process that imports the engine paid it
    from sklearn.cluster import KMeans
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):  # 2 shared cores: OpenMP oversubscription made K-means 30-50x slower
        labels = KMeans(n_clusters=k, n_init=n_init, random_state=seed).fit_predict(np.column_stack((x_m, y_m)))
    return np.asarray(labels, dtype=np.intp)


def select_nodes(x_m: Array, y_m: Array, rssi_dbm: Array, k: int, r_thresh: int, seed: int,
                 n_init: int = 1) -> npt.NDArray[np.intp]:
    """Indices (M,) of the strongest-RSSI sample of each K-means cluster with more than r_thresh members, in cluster
    label order. x, y, rssi (N,)."""
    labels = cluster_labels(x_m, y_m, k, seed, n_init)
    counts = np.bincount(labels, minlength=k)
    # strongest sample per cluster: sort by (label, -rssi, index) and take each label's first
    order = np.lexsort((np.arange(x_m.size), -rssi_dbm, labels))
    first = np.ones(order.size, dtype=bool)
    first[1:] = labels[order][1:] != labels[order][:-1]
    best = order[first]
    keep = counts[labels[best]] > r_thresh
    return np.asarray(best[keep], dtype=np.intp)


def spread_ratio(x_m: Array, y_m: Array) -> float:
    """Standard deviation of points (M,) across their principal axis / along it (0 = collinear, 1 = isotropic)."""
    pts = np.column_stack((x_m - x_m.mean(), y_m - y_m.mean()))
    s = np.linalg.svd(pts, compute_uv=False)
    return float(s[1] / s[0]) if s[0] > 0 else 0.0


def paper_iteration(x_m: Array, y_m: Array, dz_m: Array, rssi_dbm: Array, dmax_m: float, iteration: int,
                    model: PathLoss, params: PaperParams) -> Iteration | None:
    """One iteration over the N samples given (all so far). x, y (N,) local m; dz (N,) receiver height above the
    transmitter, m; rssi (N,) dBm; dmax_m: the largest pairwise haversine distance of the N positions; model: the
    calibration (P0, d0, n) that turns readings into ranges.
    None when fewer than 3 clusters survive or the kept nodes are (nearly) collinear."""
    r_thresh = iteration if params.r_thresh is None else params.r_thresh
    k = n_clusters(dmax_m, x_m.size, params)
    idx = select_nodes(x_m, y_m, rssi_dbm, k, r_thresh, params.seed, params.n_init)
    if idx.size < 3 or spread_ratio(x_m[idx], y_m[idx]) < params.min_spread_ratio:
        return None
    d = rssi_to_distance(rssi_dbm[idx], model.p0_dbm, model.d0_m, model.n)
    sol = solve(x_m[idx], y_m[idx], horizontal_range_sq(d, dz_m[idx]))
    err = sol.residual
    if params.error_norm == "rms":
        err = err / np.sqrt(idx.size - 3) if idx.size > 3 else 0.0
    return Iteration(iteration, sol.x, sol.y, float(err), int(idx.size), k, int(x_m.size), idx)


class PaperTrack:
    """The iteration history of one channel and the best iteration so far (the paper's final estimate)."""

    def __init__(self, params: PaperParams) -> None:
        self.params = params
        self.iterations: list[Iteration] = []
        self.best: Iteration | None = None

    def add(self, it: Iteration | None) -> Iteration | None:
        """Record an iteration (None = no solution) and return the best so far."""
        if it is not None:
            self.iterations.append(it)
            if self._better(it, self.best):
                self.best = it
        return self.best

    def _better(self, it: Iteration, best: Iteration | None) -> bool:
        if best is None:
            return True
        ok_new = it.n_nodes >= self.params.min_nodes
        ok_best = best.n_nodes >= self.params.min_nodes
        if ok_new != ok_best:
            return ok_new
        if not ok_new:  # neither competes: the latest provisional one (more data)
            return True
        return it.error < best.error

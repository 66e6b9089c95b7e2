"""ml's honest covariance: the cluster-robust sandwich H^-1 S H^-1 of the whitened, Huber-weighted scores, S summed
over spatial cells a few correlation distances wide (correlation left after whitening still counts), then inflated
by COVERAGE_INFLATION (runtime/model_constants.py; measured in bench/bench_accuracy.py on >= 200 simulated runs)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from rssiloc.services.estimator.ml.problem import N_THETA, Array, Problem

BLOCK_CORR = 4.0  # cell side in correlation distances: exp(-4) leaves 2% correlation between neighbouring cells
BLOCK_STEPS = 3.0  # ... and at least this many sample steps, so a cell holds a piece of track


def cell_size_m(pb: Problem, phi: float) -> float:
    """The side of a covariance cell, m: BLOCK_CORR correlation distances (exp(-step / D) = phi), at least
    BLOCK_STEPS sample steps."""
    corr_m = -pb.step_med / np.log(max(phi, 1e-3))
    return float(max(BLOCK_CORR * corr_m, BLOCK_STEPS * pb.step_med))


def block_ids(pb: Problem, cell_m: float) -> npt.NDArray[np.int64]:
    """Spatial cell (square of side cell_m) of every exact (chain) sample: scores in one cell are summed before the
    outer product, so readings that share shadowing (crossings, revisits, repeated loiter turns) count once."""
    x, y = pb.x[pb.ex], pb.y[pb.ex]
    kx, ky = np.floor(x / cell_m).astype(np.int64), np.floor(y / cell_m).astype(np.int64)
    kx, ky = kx - kx.min(), ky - ky.min()
    # one int64 key per cell, ordered as the (kx, ky) rows are: the same ids as a row-wise unique, ~10x faster
    # (no overflow below ~3e9 cells per side)
    keys = kx * (int(ky.max()) + 1) + ky
    return np.asarray(np.unique(keys, return_inverse=True)[1].reshape(-1), dtype=np.int64)


def sandwich_cov(pb: Problem, th: Array, f_scale: float, cell_m: float) -> Array:
    """Cluster-robust sandwich covariance (5, 5): H = J' W J (Huber weights W), S = sum over spatial cells of the
    cell's summed scores' outer product, plus the censored and prior rows as independent.

    The elevation term's position derivative grows as 1 / horizontal range^2 near overhead: taken at face value, the
    few samples that pass over the transmitter would claim to pin it to metres, which the antenna patterns of real
    aircraft (and NLOS) do not honour. The covariance therefore credits the pattern with explaining power, not with
    locating: its position derivative is left out here (the fit itself keeps it)."""
    e, j = pb.residuals(th, pattern_locates=False)
    w = np.where(np.abs(e) <= f_scale, 1.0, f_scale / np.maximum(np.abs(e), 1e-12))
    h = j.T @ (w[:, None] * j)
    sc = j * (w * e)[:, None]  # (R, 5) scores
    m_chain = pb.ex.size
    ids = block_ids(pb, cell_m)
    g = np.zeros((int(ids.max()) + 1, N_THETA))
    np.add.at(g, ids, sc[:m_chain])
    rest = sc[m_chain:]
    s = g.T @ g + rest.T @ rest
    n_blocks = g.shape[0]
    hinv = np.linalg.pinv(h)
    # the cluster-robust small-sample factor G / (G - 1): few cells make S noisy and low
    return np.asarray(hinv @ s @ hinv * n_blocks / max(n_blocks - 1.0, 1.0), dtype=float)

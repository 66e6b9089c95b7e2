"""ml's starting points: a coarse grid over the survey where, at each point, P0, n and tilt are solved in closed form
(the model is linear in them), so only the position is searched."""

from __future__ import annotations

import numpy as np

from rssiloc.services.estimator.ml.antenna import dipole_gain_db
from rssiloc.services.estimator.ml.problem import Array, Problem, elevation_db, range_db
from rssiloc.services.estimator.ml.robust import robust_sigma

GRID = 33  # per side: with the closed-form (P0, n) it costs GRID^2 * N flops, ~1 M for N = 1000
GRID_MARGIN = 0.5  # the grid extends the survey's box by this fraction on each side
GRID_STARTS = 3  # best distinct grid points refined
GRID_CHUNK = 128  # grid points per block of the closed-form grid: bounds its memory at GRID_CHUNK x N
LAG_GRID = 17  # per side of the latency scan's grid: a quarter of the start grid's cost, per candidate lag
# The grid only ranks starting points (the refinement uses every sample): a strided subset this large ranks them as
# well, and keeps its cost (GRID^2 x samples) flat for a 10 Hz all-day log (1M samples: 13 s -> 0.3 s per grid)
GRID_MAX_SAMPLES = 20_000
# The start grid's own subset: ranking 1089 points ~150 m apart needs far fewer readings than the fit (at N = 3,600
# the full grid was 60% of an update); bench/bench_accuracy.py unchanged within 2% at this size
START_GRID_MAX_SAMPLES = 300
# The latency scan's grids (LAG_GRID^2 + 49 points per candidate lag) rank lags on a strided subset this large of the
# merged readings: a 10 Hz one-hour flight (36,000 readings) cost ~1 s per update on 20,000 of them; the four AERPAW
# runs (1,775-1,922 merged readings) are below it, so their lags and estimates are unchanged
LAG_MAX_SAMPLES = 2_000


def closed_form_grid(pb: Problem, gx: Array, gy: Array, max_samples: int = GRID_MAX_SAMPLES
                     ) -> tuple[Array, Array, Array, Array]:
    """For grid points (G,) m: the least-squares P0, n, tilt (with priors) and cost over the exact samples (a
    strided subset of `max_samples` of them when there are more)."""
    ex = pb.ex if pb.ex.size <= max_samples else pb.ex[:: -(-pb.ex.size // max_samples)]
    x, y, dz, r = pb.x[ex], pb.y[ex], pb.dz[ex], pb.r[ex]
    axis = None if pb.axis is None else tuple(v[ex][None, :] for v in pb.axis)
    # the features in float32 (good to 1e-4 dB: the grid only ranks), their sums in float64
    x32, y32, gx32, gy32 = (v.astype(np.float32) for v in (x, y, gx, gy))
    dz2 = (dz * dz).astype(np.float32)[None, :]
    m = float(x.size)
    s, p = pb.scale, pb.prior
    w = np.array([(s / p.p0_sd_db) ** 2, (s / p.n_sd) ** 2, (s / p.tilt_sd) ** 2])
    mu = np.array([p.p0_dbm, p.n, p.tilt])
    a = np.empty((gx.size, 3, 3))
    b = np.empty((gx.size, 3))
    for lo in range(0, gx.size, GRID_CHUNK):  # blocks of grid points: memory GRID_CHUNK x M, not G x M
        sl = slice(lo, lo + GRID_CHUNK)
        ddx, ddy = gx32[sl, None] - x32[None, :], gy32[sl, None] - y32[None, :]
        h2 = ddx * ddx
        h2 += ddy * ddy
        d2, g32 = range_db(h2, dz2, pb.d0)  # (B, M)
        g = g32.astype(float)
        if axis is None:
            q = elevation_db(h2, d2).astype(float)  # (B, M)
        else:
            q = dipole_gain_db(axis[0], axis[1], axis[2], ddx, ddy, dz[None, :], dtype=np.float32)[0]
        del ddx, ddy, h2, d2, g32
        a[sl, 0, 0] = m + w[0]
        a[sl, 0, 1] = a[sl, 1, 0] = g.sum(1)
        a[sl, 0, 2] = a[sl, 2, 0] = q.sum(1)
        a[sl, 1, 1] = (g * g).sum(1) + w[1]
        a[sl, 1, 2] = a[sl, 2, 1] = (g * q).sum(1)
        a[sl, 2, 2] = (q * q).sum(1) + w[2]
        b[sl] = np.column_stack((np.full(g.shape[0], r.sum()), g @ r, q @ r))
    b += w * mu
    th = np.asarray(np.linalg.solve(a, b[:, :, None])[:, :, 0], dtype=float)
    # sum (r - P0 - n g - tilt q)^2 + sum w (th - mu)^2 = r'r + w mu'mu - 2 b'th + th' A th, and A th = b
    cost: Array = float(r @ r) + float(w @ (mu * mu)) - np.einsum("gi,gi->g", b, th)
    return th[:, 0], th[:, 1], th[:, 2], cost


def grid_starts(pb: Problem, size: int = GRID, n_starts: int = GRID_STARTS,
                max_samples: int = GRID_MAX_SAMPLES) -> list[Array]:
    """The best `n_starts` distinct points of a size x size grid over the survey (and GRID_MARGIN beyond it), each
    as theta (5,) = x, y, P0, n, tilt."""
    x0, x1, y0, y1 = pb.x.min(), pb.x.max(), pb.y.min(), pb.y.max()
    span = max(x1 - x0, y1 - y0, 50.0)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    half = span * (0.5 + GRID_MARGIN)
    ax = np.linspace(cx - half, cx + half, size)
    ay = np.linspace(cy - half, cy + half, size)
    gx, gy = (v.ravel() for v in np.meshgrid(ax, ay))
    p0, n, tilt, cost = closed_form_grid(pb, gx, gy, max_samples)
    n_lo, n_hi = 0.8, 8.0  # a grid point that needs an unphysical n is not a start
    cost = np.where((n >= n_lo) & (n <= n_hi), cost, np.inf)
    starts: list[Array] = []
    cell = 2 * half / (size - 1)
    for k in np.argsort(cost):
        if not np.isfinite(cost[k]) or len(starts) == n_starts:
            break
        if all(np.hypot(gx[k] - s[0], gy[k] - s[1]) > 2.5 * cell for s in starts):
            starts.append(np.array([gx[k], gy[k], p0[k], n[k], tilt[k]]))
    return starts


def local_scale(pb: Problem, th: Array, max_samples: int = GRID_MAX_SAMPLES) -> float:
    """Robust residual scale (dB) at the best point of a fine closed-form grid around a coarse grid point th: the
    coarse grid's spacing alone (~10-20 m) changes the scale more than a wrong pairing does."""
    half = max(pb.x.max() - pb.x.min(), pb.y.max() - pb.y.min(), 50.0) * (0.5 + GRID_MARGIN) / (LAG_GRID - 1)
    ax = np.linspace(-half, half, 7)
    gx, gy = (v.ravel() for v in np.meshgrid(th[0] + ax, th[1] + ax))
    p0, n, tilt, cost = closed_form_grid(pb, gx, gy, max_samples)
    k = int(np.argmin(cost))
    return robust_sigma(pb.predicted(np.array([gx[k], gy[k], p0[k], n[k], tilt[k]]))[pb.ex] - pb.r[pb.ex])

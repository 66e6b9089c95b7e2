"""ml's 95% region from a posterior over the transmitter's position under correlated shadowing (issue 23).

Entry: `posterior_region(pb, th, radius_hint_m)` -> `Region` (95% circle, second moment, 95% HPD area and pieces).
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.sparse
import scipy.sparse.csgraph
from scipy.spatial import cKDTree

from rssiloc.services.estimator.ml.antenna import dipole_gain_db
from rssiloc.services.estimator.ml.problem import Array, Problem, elevation_db, range_db

CORR_MIN_M = 30.0  # the shortest correlation distance the region assumes (urban shadowing: 20-50 m, Gudmundson)
CORR_FACTORS = (1.0, 2.0, 4.0)  # L candidates, x max(CORR_MIN_M, bin size)
SHARE_MIN = 0.5  # the least share of the residual variance taken as correlated
SHARES = (SHARE_MIN, 0.75, 0.95)
BIN_MAX = 150  # bins in the Gaussian process: B^3 / 3 flops per Cholesky, B^2 per grid point (200 bins, 33 / 25
# grids and 20 hyperparameter pairs cost 53 ms there for the same coverage, bench_worlds within a seed or two)
COARSE = 25  # per side of the coarse grid over the survey and COARSE_MARGIN beyond
COARSE_MARGIN = 1.5  # the coarse grid extends the survey's box by this fraction of its span on each side: early in a
# flight the transmitter is often outside what has been flown
FINE = 21  # per side of the fine grid about ml's point
FINE_HINTS = 2.5  # its half-width in ml's own (local) 95% radii ...
FINE_MIN_CELLS = 1.5  # ... and at least this many coarse cells
EXTRA_MODES = 2  # fine grids about other places the coarse grid gives ...
EXTRA_MIN_MASS = 0.02  # ... at least this probability
PROB = 0.95
FEATURE_BLOCK = 16_384  # (bin, candidate) pairs per block of _features: ~64 kB per float32 temporary, in the cache
# The position's prior: Gaussian about the survey's centre, sd PRIOR_SPANS x its span. The operator flies where the
# transmitter is believed to be; without it the posterior's far tail (a distant transmitter fits nearly flat readings
# with a lower n) holds ~5% of the mass over a huge area and the 95% circle doubled (afar's lawnmower at 10 min:
# median radius 511 m over 30 seeds without it, 302 m over 16 with it, for a 41-46 m median error; every truth inside)
PRIOR_SPANS = 1.0
MAX_PLACES = 4  # the region's largest parts reported (Region.places), largest first


@dataclass(frozen=True)
class Place:
    """One part of the 95% set: its centre of mass x, y (local m), its posterior probability, and the radius (m)
    of the circle about that centre holding PROB of the part's own mass."""

    x: float
    y: float
    mass: float
    radius_m: float


@dataclass(frozen=True)
class Region:
    """radius95_m: the circle about the reported point holding PROB of the posterior; cov_xy (2, 2) m^2: the
    posterior's second moment about the point; area95_m2: the highest-density set holding PROB; pieces: its
    connected parts (cells that touch); top_mass: the posterior probability of the largest part; corr_m and
    share: the Gaussian process's L (m) and correlated share used; bins: readings' bins fitted."""

    radius95_m: float
    cov_xy: Array
    area95_m2: float
    pieces: int
    top_mass: float
    corr_m: float
    share: float
    bins: int
    mean_x: float = float("nan")  # the posterior mean, local m
    mean_y: float = float("nan")
    places: tuple[Place, ...] = ()  # the largest parts of the 95% set (at most MAX_PLACES), largest first
    mode_x: float = float("nan")  # the densest cell's centre, local m (bench/bench_point_choice.py: not the point)
    mode_y: float = float("nan")



@dataclass(frozen=True)
class _Bins:
    x: Array
    y: Array
    dz: Array
    r: Array
    k: Array  # readings per bin
    axis: tuple[Array, Array, Array] | None
    cell_m: float


def _cells(x: Array, y: Array, cell_m: float) -> npt.NDArray[np.intp]:
    """The square cell of side cell_m of each point (N,), numbered 0.. in order of first sorted key."""
    kx = np.floor((x - x.min()) / cell_m).astype(np.int64)
    ky = np.floor((y - y.min()) / cell_m).astype(np.int64)
    return np.asarray(np.unique(kx * (int(ky.max()) + 1) + ky, return_inverse=True)[1].reshape(-1), dtype=np.intp)


def _bin(pb: Problem, ids: npt.NDArray[np.intp], cell_m: float) -> _Bins:
    """The exact readings averaged over their cells `ids` (_cells) of side cell_m (the receive dipole's axis: the
    mean, as a direction)."""
    ex = pb.ex
    nb = int(ids.max()) + 1
    k = np.bincount(ids, minlength=nb).astype(float)

    def mean(v: Array) -> Array:
        return np.bincount(ids, weights=v, minlength=nb) / k

    axis = None
    if pb.axis is not None:
        a = [mean(v[ex]) for v in pb.axis]
        norm = np.maximum(np.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2), 1e-9)
        axis = (a[0] / norm, a[1] / norm, a[2] / norm)
    return _Bins(mean(pb.x[ex]), mean(pb.y[ex]), mean(pb.dz[ex]), mean(pb.r[ex]), k, axis, cell_m)


def bins_for(pb: Problem) -> _Bins:
    """Bins of CORR_MIN_M / 3 (a third of the shortest correlation assumed: readings inside share ~90% of their
    shadowing), widened until at most BIN_MAX."""
    x, y = pb.x[pb.ex], pb.y[pb.ex]
    cell = CORR_MIN_M / 3.0
    ids = _cells(x, y, cell)
    while (count := int(ids.max()) + 1) > BIN_MAX:
        cell *= 1.1 * np.sqrt(count / BIN_MAX)
        ids = _cells(x, y, cell)
    return _bin(pb, ids, cell)


def _features(b: _Bins, d0: float, gx: Array, gy: Array) -> Array:
    """-10 log10(d / d0) and the pattern term for candidate positions gx, gy (G,): (2, G, B) dB, [0] the first,
    [1] the second (so each [k].T is a Fortran-ordered (B, G) that LAPACK takes without a copy)."""
    out = np.empty((2, gx.size, b.x.size))
    # in float32 (good to 1e-4 dB, far inside the shadowing), handed back in float64 for the solves
    x, y, dz2 = (v.astype(np.float32)[None, :] for v in (b.x, b.y, b.dz * b.dz))
    axis = None if b.axis is None else (b.axis[0][None, :], b.axis[1][None, :], b.axis[2][None, :])
    step = max(1, FEATURE_BLOCK // b.x.size)
    for lo in range(0, gx.size, step):  # blocks of candidates whose temporaries stay in the cache
        sl = slice(lo, lo + step)
        ddx = gx[sl].astype(np.float32)[:, None] - x
        ddy = gy[sl].astype(np.float32)[:, None] - y
        h2 = ddx * ddx
        h2 += ddy * ddy
        d2, out[0, sl] = range_db(h2, dz2, d0)
        if axis is None:
            out[1, sl] = elevation_db(h2, d2)
        else:
            out[1, sl] = dipole_gain_db(*axis, ddx, ddy, b.dz[None, :], dtype=np.float32)[0]
    return out


def _shape(b: _Bins, kernel: Array, share: float) -> Array:
    """C / v for bins b given kernel = exp(-d / L) (B, B): share kernel + (1 - share) / k on the diagonal."""
    c = share * kernel
    c[np.diag_indices_from(c)] += (1.0 - share) / b.k
    return c


def fit_hyper(b: _Bins, resid: Array, dist: Array) -> tuple[float, float, float]:
    """(v, L, share) maximising the Gaussian evidence of the bins' mean residuals `resid` (B,) dB at ml's fit, L and
    share on their grids (clipped from below), v in closed form: v = e' R^-1 e / B."""
    best: tuple[float, float, float, float] | None = None
    base = max(CORR_MIN_M, b.cell_m)
    for fac in CORR_FACTORS:
        kernel = np.exp(-dist / (base * fac))
        for share in SHARES:
            try:
                c = scipy.linalg.cho_factor(_shape(b, kernel, share), lower=True, check_finite=False)
            except np.linalg.LinAlgError:
                continue
            v = float(resid @ scipy.linalg.cho_solve(c, resid, check_finite=False)) / resid.size
            ll = -0.5 * resid.size * np.log(max(v, 1e-12)) - float(np.sum(np.log(np.diag(c[0]))))
            if best is None or ll > best[0]:
                best = (ll, v, base * fac, share)
    if best is None:
        return float(np.mean(resid**2)), base, SHARE_MIN
    return best[1], best[2], best[3]


@dataclass(frozen=True)
class _Whitened:
    """The bins' Gaussian process once factorised: chol (B, B) lower, v its variance (dB^2), and the readings w and
    the constant's column z1 (B,) whitened by it."""

    chol: Array
    v: float
    w: Array
    z1: Array


def whiten(b: _Bins, chol: Array, v: float) -> _Whitened:
    """The readings and the constant column of bins b whitened by the factor chol (B, B) of C / v."""
    z = scipy.linalg.solve_triangular(chol, np.column_stack((b.r, np.ones_like(b.r))), lower=True, check_finite=False)
    return _Whitened(chol, v, np.ascontiguousarray(z[:, 0]), np.ascontiguousarray(z[:, 1]))


def log_posterior(b: _Bins, pb: Problem, wh: _Whitened, gx: Array, gy: Array) -> Array:
    """log p(position | readings) + const at gx, gy (G,): P0, n and the pattern term integrated out under the
    prior (a Gaussian integral: the generalised least-squares fit with the prior's rows, and half the log det of
    its normal matrix)."""
    p = pb.prior
    sd = np.array([p.p0_sd_db, p.n_sd, p.tilt_sd])
    mu = np.array([p.p0_dbm, p.n, p.tilt])
    n_g = gx.size
    # both features whitened in one solve, in place: (B, 2G) in Fortran order is the (2, G, B) block as it lies
    z = scipy.linalg.solve_triangular(wh.chol, _features(b, pb.d0, gx, gy).reshape(2 * n_g, -1).T, lower=True,
                                      overwrite_b=True, check_finite=False)
    zg, zq = z[:, :n_g], z[:, n_g:]
    w, z1, v = wh.w, wh.z1, wh.v
    a = np.empty((n_g, 3, 3))
    rhs = np.empty((n_g, 3))
    a[:, 0, 0] = z1 @ z1
    a[:, 0, 1] = a[:, 1, 0] = z1 @ zg
    a[:, 0, 2] = a[:, 2, 0] = z1 @ zq
    a[:, 1, 1] = np.einsum("bg,bg->g", zg, zg)
    a[:, 1, 2] = a[:, 2, 1] = np.einsum("bg,bg->g", zg, zq)
    a[:, 2, 2] = np.einsum("bg,bg->g", zq, zq)
    rhs[:, 0], rhs[:, 1], rhs[:, 2] = z1 @ w, w @ zg, w @ zq
    a /= v
    rhs /= v
    a[:, [0, 1, 2], [0, 1, 2]] += 1.0 / sd**2
    rhs += mu / sd**2
    beta = np.linalg.solve(a, rhs[:, :, None])[:, :, 0]
    # (w - Z beta)'(w - Z beta) / v + |(beta - mu) / sd|^2 = w'w / v + mu' P mu - rhs' beta (the normal equations)
    quad = float(w @ w) / v + float(np.sum((mu / sd) ** 2)) - np.einsum("gi,gi->g", rhs, beta)
    logdet = np.linalg.slogdet(a)[1]
    return np.asarray(-0.5 * quad - 0.5 * logdet, dtype=float)


def _grid(cx: float, cy: float, half: float, size: int) -> tuple[Array, Array, float]:
    ax = np.linspace(cx - half, cx + half, size)
    gx, gy = np.meshgrid(ax, ax + (cy - cx))
    return gx.ravel(), gy.ravel(), float(ax[1] - ax[0])


@dataclass(frozen=True)
class Posterior:
    """The posterior over candidate positions: px, py (P,) local m, mass (P,) summing to 1, area (P,) m^2 of each
    cell (coarse and fine cells together, none overlapping); L and share used; bins."""

    px: Array
    py: Array
    mass: Array
    area: Array
    corr_m: float
    share: float
    bins: int

    def level_at(self, x: float, y: float) -> float:
        """The credible level of the highest-density set whose edge passes through (x, y): the mass of the cells
        denser than the cell nearest (x, y). The truth is inside the 95% set when this is <= 0.95."""
        i = int(np.argmin(np.hypot(self.px - x, self.py - y) / np.sqrt(self.area)))
        dens = self.mass / self.area
        return float(self.mass[dens > dens[i]].sum())


def posterior(pb: Problem, th: Array, radius_hint_m: float,
              centres: Sequence[tuple[float, float]] = ()) -> Posterior | None:
    """The posterior about ml's solution th (5,) (x, y, P0, n, tilt) on Problem pb: a coarse grid over the survey
    and COARSE_MARGIN beyond, a fine one about th of half-width FINE_HINTS x radius_hint_m (ml's own local 95%
    radius, at least FINE_MIN_CELLS coarse cells), and fine ones about up to EXTRA_MODES other places the coarse
    grid gives EXTRA_MIN_MASS or more (a sharp mode's mass is not measured by a cell centre that misses its peak),
    the caller's `centres` (x, y) first (ml's mirror: a mode the coarse grid can miss entirely). None when too few
    bins to fit a Gaussian process (< 8)."""
    b = bins_for(pb)
    if b.x.size < 8:
        return None
    dist = np.hypot(b.x[:, None] - b.x[None, :], b.y[:, None] - b.y[None, :])
    g0, q0 = _features(b, pb.d0, np.array([th[0]]), np.array([th[1]]))[:, 0]
    resid = b.r - (th[2] + th[3] * g0 + th[4] * q0)
    v, corr, share = fit_hyper(b, resid - np.mean(resid), dist)
    wh = whiten(b, np.asarray(np.linalg.cholesky(_shape(b, np.exp(-dist / corr), share)), dtype=float), v)

    x0, x1, y0, y1 = pb.x.min(), pb.x.max(), pb.y.min(), pb.y.max()
    span = max(x1 - x0, y1 - y0, 50.0)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    prior_sd = PRIOR_SPANS * span

    def log_post(gx: Array, gy: Array) -> Array:
        lp = log_posterior(b, pb, wh, gx, gy) - 0.5 * ((gx - cx) ** 2 + (gy - cy) ** 2) / prior_sd**2
        return np.where(np.isfinite(lp), lp, -np.inf)

    cgx, cgy, c_step = _grid(cx, cy, span * (0.5 + COARSE_MARGIN), COARSE)
    lp_c = log_post(cgx, cgy)
    boxes = [(float(th[0]), float(th[1]), min(max(FINE_HINTS * radius_hint_m, FINE_MIN_CELLS * c_step), span))]
    extra_half = FINE_MIN_CELLS * c_step
    w_c = np.exp(lp_c - lp_c.max()) if np.isfinite(lp_c.max()) else np.zeros_like(lp_c)
    w_c /= max(float(w_c.sum()), 1e-300)
    places = [(float(x), float(y)) for x, y in centres if np.isfinite(x) and np.isfinite(y)]
    places += [(float(cgx[k]), float(cgy[k])) for k in np.argsort(-w_c)[:4 * EXTRA_MODES] if w_c[k] >= EXTRA_MIN_MASS]
    for px, py in places:
        if len(boxes) > EXTRA_MODES:
            break
        # as wide as FINE_MIN_CELLS coarse cells, or narrower where that would overlap a box already placed
        room = min(max(abs(px - bx), abs(py - by)) - bh for bx, by, bh in boxes)
        if room >= 0.25 * extra_half:
            boxes.append((px, py, min(extra_half, room)))
    fine = [(*_grid(bx, by, bh, FINE), bx, by, bh) for bx, by, bh in boxes]
    lp_f = [log_post(gx, gy) for gx, gy, _st, _bx, _by, _bh in fine]
    # the coarse cells a fine grid covers are replaced by it (cell centres inside its box)
    inside = np.zeros(cgx.size, dtype=bool)
    for _gx, _gy, st, bx, by, bh in fine:
        inside |= (np.abs(cgx - bx) <= bh + 0.5 * st) & (np.abs(cgy - by) <= bh + 0.5 * st)
    top = max(float(lp_c.max()), *(float(lp.max()) for lp in lp_f))
    if not np.isfinite(top):
        return None
    m_c = np.where(inside, 0.0, np.exp(lp_c - top) * c_step**2)
    m_f = [np.exp(lp - top) * f[2] ** 2 for lp, f in zip(lp_f, fine, strict=True)]
    total = float(m_c.sum() + sum(float(m.sum()) for m in m_f))
    return Posterior(np.concatenate((cgx, *(f[0] for f in fine))), np.concatenate((cgy, *(f[1] for f in fine))),
                     np.concatenate((m_c, *m_f)) / total,
                     np.concatenate((np.full(cgx.size, c_step**2), *(np.full(f[0].size, f[2] ** 2) for f in fine))),
                     float(corr), float(share), int(b.x.size))


def summarise(post: Posterior, x: float, y: float, prob: float = PROB) -> Region:
    """The Region of a posterior about the reported point (x, y)."""
    dx, dy = post.px - x, post.py - y
    mass = post.mass
    dist_pt = np.hypot(dx, dy)
    order = np.argsort(dist_pt)
    k = min(int(np.searchsorted(np.cumsum(mass[order]), prob)), order.size - 1)
    radius = float(dist_pt[order[k]]) + 0.5 * float(np.sqrt(post.area[order[k]]))
    # the spread inside each cell (uniform: side^2 / 12) counts too, or a posterior sharper than a cell has none
    within = float(mass @ post.area) / 12.0
    cov = np.array([[mass @ (dx * dx) + within, mass @ (dx * dy)], [mass @ (dx * dy), mass @ (dy * dy) + within]])
    by_dens = np.argsort(-(mass / post.area))
    kd = int(np.searchsorted(np.cumsum(mass[by_dens]), prob)) + 1
    hpd = by_dens[:kd]
    area95 = float(post.area[hpd].sum())
    n_pieces, labels = _pieces(post.px[hpd], post.py[hpd], 0.5 * np.sqrt(post.area[hpd]))
    piece_mass = np.bincount(labels, weights=mass[hpd], minlength=n_pieces)
    places = tuple(_place(post, hpd[labels == k], prob) for k in np.argsort(-piece_mass)[:MAX_PLACES])
    return Region(radius, cov, area95, n_pieces, float(piece_mass.max()), post.corr_m, post.share, post.bins,
                  float(mass @ post.px), float(mass @ post.py), places, float(post.px[by_dens[0]]),
                  float(post.py[by_dens[0]]))


def _place(post: Posterior, cells: npt.NDArray[np.intp], prob: float) -> Place:
    """The Place of the posterior's cells `cells` (indices into post): centre of mass, mass, and its PROB circle."""
    m = post.mass[cells]
    total = float(m.sum())
    x, y = float(m @ post.px[cells]) / total, float(m @ post.py[cells]) / total
    dist = np.hypot(post.px[cells] - x, post.py[cells] - y)
    order = np.argsort(dist)
    k = min(int(np.searchsorted(np.cumsum(m[order]), prob * total)), order.size - 1)
    return Place(x, y, total, float(dist[order[k]]) + 0.5 * float(np.sqrt(post.area[cells[order[k]]])))


def _pieces(x: Array, y: Array, half: Array) -> tuple[int, npt.NDArray[np.intp]]:
    """Connected parts of a set of square cells (centres x, y (C,) m, half-sides (C,) m): cells that touch or
    overlap are one part (the coarse and fine grids' cells mixed). (count, label of each cell)."""
    pts = np.column_stack((x, y))
    pairs = cKDTree(pts).query_pairs(2.0 * float(half.max()) * 1.001, p=np.inf, output_type="ndarray")
    if pairs.size:
        i, j = pairs[:, 0], pairs[:, 1]
        touch = np.maximum(np.abs(x[i] - x[j]), np.abs(y[i] - y[j])) <= (half[i] + half[j]) * 1.001
        i, j = i[touch], j[touch]
    else:
        i = j = np.zeros(0, dtype=np.intp)
    graph = scipy.sparse.coo_matrix((np.ones(i.size), (i, j)), shape=(x.size, x.size))
    n, labels = scipy.sparse.csgraph.connected_components(graph, directed=False)
    return int(n), np.asarray(labels, dtype=np.intp)


def posterior_region(pb: Problem, th: Array, radius_hint_m: float,
                     centres: Sequence[tuple[float, float]] = ()) -> Region | None:
    """The Region about ml's solution th (5,) on Problem pb (see posterior); None when posterior is None."""
    post = posterior(pb, th, radius_hint_m, centres)
    return None if post is None else summarise(post, float(th[0]), float(th[1]))

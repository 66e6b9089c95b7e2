"""ml's posterior region under correlated shadowing (services/estimator/ml/region.py): its likelihood against a
direct dense computation, its coverage on data drawn from its own model (seeded Monte Carlo), two pieces for a
straight track's mirror, its densest cell (the mode), and the Estimate that carries it."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats

from rssiloc.schemas.messages import Estimate
from rssiloc.services.estimator.engine import EngineConfig, Estimator
from rssiloc.services.estimator.ml import region as R
from rssiloc.services.estimator.ml.prior import Prior, weak_prior
from rssiloc.services.estimator.ml.problem import Problem, make_problem
from rssiloc.services.estimator.ml.readings import Readings
from rssiloc.services.runtime.geo.frame import LocalFrame

P0, N_EXP, ALT = -40.0, 2.5, 40.0


def lawnmower(step_m: float = 10.0, half_m: float = 200.0, lane_m: float = 40.0) -> np.ndarray:
    """(N, 2) local m: east-west lanes lane_m apart over a square of side 2 half_m, a reading every step_m."""
    lanes = []
    for k, y in enumerate(np.arange(-half_m, half_m + 1, lane_m)):
        x = np.arange(-half_m, half_m + 1, step_m)
        lanes.append(np.column_stack((x if k % 2 == 0 else x[::-1], np.full(x.size, y))))
    return np.concatenate(lanes)


def problem(pts: np.ndarray, tx: np.ndarray, err_db: np.ndarray, prior: Prior) -> Problem:
    dz = np.full(pts.shape[0], ALT)
    r = P0 - 10 * N_EXP * np.log10(np.sqrt(np.sum((pts - tx) ** 2, axis=1) + dz**2)) + err_db
    flags = np.zeros(pts.shape[0], dtype=bool)
    return make_problem(Readings(pts[:, 0], pts[:, 1], dz, r), flags, flags, 1.0, prior)


def test_the_grid_likelihood_is_the_dense_gaussian_marginal_up_to_a_constant() -> None:
    """log_posterior's closed form (whitened GLS with the prior's rows, half log det of its normal matrix) against
    the marginal of the readings, N(X mu, v R + X V X'), computed densely: they differ by one constant."""
    rng = np.random.default_rng(3)
    pts = lawnmower(step_m=25.0)
    prior = Prior(-45.0, 8.0, 2.2, 0.5, 0.0, 1.0)
    pb = problem(pts, np.array([30.0, -50.0]), np.asarray(rng.normal(0.0, 3.0, pts.shape[0])), prior)
    b = R.bins_for(pb)
    dist = np.hypot(b.x[:, None] - b.x[None, :], b.y[:, None] - b.y[None, :])
    v, corr, share = 9.0, 45.0, 0.7
    shape = R._shape(b, np.exp(-dist / corr), share)
    gx, gy = np.array([30.0, -100.0, 150.0, 0.0]), np.array([-50.0, 80.0, 10.0, 0.0])
    ours = R.log_posterior(b, pb, R.whiten(b, np.asarray(np.linalg.cholesky(shape), dtype=float), v), gx, gy)
    g, q = R._features(b, pb.d0, gx, gy)
    mu = np.array([prior.p0_dbm, prior.n, prior.tilt])
    var = np.diag([prior.p0_sd_db, prior.n_sd, prior.tilt_sd]) ** 2
    dense = []
    for k in range(gx.size):
        x = np.column_stack((np.ones(b.x.size), g[k], q[k]))
        dense.append(scipy.stats.multivariate_normal(x @ mu, v * shape + x @ var @ x.T).logpdf(b.r))
    diff = np.asarray(dense) - ours
    assert np.ptp(diff) < 1e-6 * max(1.0, float(np.abs(diff).max()))


@pytest.mark.timeout(300)
def test_the_95_percent_set_holds_the_truth_95_percent_of_the_time_on_its_own_model() -> None:
    """Shadowing drawn from the region's own model (5 dB correlated over 40 m, 2 dB independent), 60 seeded
    flights: the truth's credible level is <= 0.95 in 0.95 of them (binomial sd 0.028: tolerance 0.85-1.0)."""
    rng = np.random.default_rng(11)
    pts = lawnmower()
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    chol = np.linalg.cholesky(25.0 * np.exp(-d / 40.0) + 4.0 * np.eye(pts.shape[0]))
    levels = []
    for _ in range(60):
        tx = rng.uniform(-150.0, 150.0, 2)
        pb = problem(pts, tx, chol @ rng.standard_normal(pts.shape[0]), weak_prior(N_EXP))
        post = R.posterior(pb, np.array([tx[0], tx[1], P0, N_EXP, 0.0]), 30.0)
        assert post is not None and abs(float(post.mass.sum()) - 1.0) < 1e-9
        levels.append(post.level_at(float(tx[0]), float(tx[1])))
    coverage = float(np.mean(np.asarray(levels) <= R.PROB))
    assert 0.85 <= coverage <= 1.0, coverage


def test_the_mode_is_the_densest_cell_not_the_heaviest() -> None:
    """A coarse cell holding the most mass over a large area loses the mode to a small fine cell that is denser;
    the mean is the mass-weighted centre (closed forms on a hand-built posterior)."""
    post = R.Posterior(px=np.array([0.0, 100.0, 104.0]), py=np.array([0.0, 0.0, 0.0]),
                       mass=np.array([0.6, 0.3, 0.1]), area=np.array([400.0, 16.0, 16.0]), corr_m=30.0, share=0.5,
                       bins=10)
    reg = R.summarise(post, 0.0, 0.0)
    assert (reg.mode_x, reg.mode_y) == (100.0, 0.0)
    assert reg.mean_x == pytest.approx(0.3 * 100.0 + 0.1 * 104.0)


def test_a_straight_track_gives_two_pieces_one_each_side() -> None:
    """Readings on one line read alike from a point and its mirror (ml's mirror fit gives the region its place):
    the posterior has a piece each side, neither near all of the probability, and the circle holds both."""
    rng = np.random.default_rng(5)
    x = np.arange(-300.0, 301.0, 5.0)
    pts = np.column_stack((x, np.zeros(x.size)))
    tx = np.array([40.0, 120.0])
    pb = problem(pts, tx, rng.normal(0.0, 1.0, x.size), weak_prior(N_EXP))
    reg = R.posterior_region(pb, np.array([tx[0], tx[1], P0, N_EXP, 0.0]), 20.0, [(tx[0], -tx[1])])
    assert reg is not None
    assert reg.pieces >= 2 and 0.3 < reg.top_mass < 0.8
    assert reg.radius95_m > 2 * tx[1] - 40.0  # reaches the mirror at (40, -120)
    # its places: one about the truth, one about the mirror, their masses those of the pieces
    assert 2 <= len(reg.places) <= R.MAX_PLACES
    assert [p.mass for p in reg.places] == sorted((p.mass for p in reg.places), reverse=True)
    assert reg.places[0].mass == pytest.approx(reg.top_mass)
    assert sum(p.mass for p in reg.places) <= R.PROB + 0.05
    near = [min(np.hypot(p.x - cx, p.y - cy) for p in reg.places[:2]) for cx, cy in ((40.0, 120.0), (40.0, -120.0))]
    assert max(near) < 60.0, near
    assert all(0 < p.radius_m < 200.0 for p in reg.places[:2])


def test_the_estimate_carries_the_region_and_the_flag_turns_it_off() -> None:
    rng = np.random.default_rng(2)
    pts = lawnmower(step_m=5.0)
    tx = np.array([60.0, -30.0])
    dz = np.full(pts.shape[0], ALT)
    r = P0 - 10 * N_EXP * np.log10(np.sqrt(np.sum((pts - tx) ** 2, axis=1) + dz**2)) + rng.normal(0, 3, dz.size)
    frame = LocalFrame(35.72, -78.69)
    lat, lon = frame.to_geodetic(pts[:, 0], pts[:, 1])
    t_ns = (np.arange(dz.size) * 1e9).astype(np.int64)

    def final(posterior_region: bool) -> Estimate:
        eng = Estimator(EngineConfig(site="gcs", methods=("ml",), every=10**9, posterior_region=posterior_region))
        eng.extend("v1", 0, t_ns, lat, lon, dz, r, np.full((dz.size, 3), np.nan))
        return eng.finish().estimates[-1]

    with_region, without = final(True), final(False)
    assert with_region.region_pieces is not None and with_region.region_pieces >= 1
    assert with_region.region_area_m2 is not None and with_region.region_area_m2 > 0
    assert with_region.region_top_mass is not None and 0.0 < with_region.region_top_mass <= 1.0
    assert with_region.shadowing_corr_m is not None and with_region.shadowing_corr_m >= R.CORR_MIN_M
    assert with_region.radius95_m is not None and with_region.radius95_m > 0
    assert with_region.region_places is not None and len(with_region.region_places) == min(
        with_region.region_pieces, R.MAX_PLACES)
    top = with_region.region_places[0]
    assert top.mass == pytest.approx(with_region.region_top_mass)
    top_x, top_y = frame.to_local([top.lat], [top.lon])
    est_x, est_y = frame.to_local([with_region.lat], [with_region.lon])
    # the largest place is about ml's point, and reaches it
    assert np.hypot(top_x[0] - est_x[0], top_y[0] - est_y[0]) <= top.radius_m
    assert without.region_pieces is None and without.shadowing_corr_m is None and without.region_places is None
    assert (with_region.lat, with_region.lon) == (without.lat, without.lon)  # the point is ml's either way


@pytest.mark.parametrize("case", ["one place", "constant power", "spread over 500 km", "40 dB noise"])
def test_degenerate_readings_give_no_region_or_a_finite_one(case: str) -> None:
    n = 50
    rng = np.random.default_rng(0)
    x, y, r = {"one place": (np.zeros(n), np.zeros(n), np.full(n, -60.0)),
               "constant power": (np.arange(n) * 10.0, np.zeros(n), np.full(n, -60.0)),
               "spread over 500 km": (np.arange(n) * 1e4, np.zeros(n), rng.normal(-60.0, 3.0, n)),
               "40 dB noise": (np.arange(n) * 1e-3, np.arange(n) * 1e-3, rng.normal(-60.0, 40.0, n))}[case]
    flags = np.zeros(n, dtype=bool)
    rd = Readings(np.asarray(x, dtype=float), np.asarray(y, dtype=float), np.full(n, ALT), np.asarray(r, dtype=float))
    pb = make_problem(rd, flags, flags, 1.0, weak_prior())
    reg = R.posterior_region(pb, np.array([0.0, 0.0, P0, 2.0, 0.0]), 10.0)
    if reg is not None:
        assert np.isfinite(reg.radius95_m) and np.all(np.isfinite(reg.cov_xy)) and 0.0 < reg.top_mass <= 1.0 + 1e-9

"""Closed-form checks of the estimator's numerics: path loss, multilateration, hull diameter, paper, calibration."""

from __future__ import annotations

import numpy as np
import pytest

from rssiloc.services.estimator.calibration import fit_pathloss
from rssiloc.services.estimator.hull import max_pairwise_haversine_m
from rssiloc.services.estimator.loiter import detect_first_loiter
from rssiloc.services.estimator.multilateration import solve
from rssiloc.services.estimator.paper import PaperParams, PaperTrack, paper_iteration, select_nodes
from rssiloc.services.estimator.pathloss import PathLoss, distance_to_rssi, horizontal_range_sq, rssi_to_distance
from rssiloc.services.estimator.svd import svd_estimate
from rssiloc.services.runtime.geo.frame import LocalFrame, geodesic_distance_m, haversine_m
from tests.support.synthetic import circle_xy, flight

SITES = [(40.806, 29.359), (69.65, 18.96), (-33.9, 151.2), (0.5, 179.9995)]  # GTU, 69 N, south, antimeridian


def test_pathloss_round_trip_and_reference() -> None:
    d = np.array([1.0, 100.0, 1234.5])
    r = distance_to_rssi(d, -40.0, 100.0, 2.7)
    assert r[1] == pytest.approx(-40.0)
    assert r[0] == pytest.approx(-40.0 + 54.0)  # 27 dB per decade
    np.testing.assert_allclose(rssi_to_distance(r, -40.0, 100.0, 2.7), d, rtol=1e-12)
    assert horizontal_range_sq(50.0, 100.0) == pytest.approx(-7500.0)  # unclipped by design


def test_solve_exact_square_and_sign_convention() -> None:
    x = np.array([0.0, 100.0, 0.0, 100.0])
    y = np.array([0.0, 0.0, 100.0, 100.0])
    tx, ty = 30.0, 70.0  # y > 0: the paper's printed +2y_i would mirror it
    sol = solve(x, y, (x - tx) ** 2 + (y - ty) ** 2)
    assert (sol.x, sol.y) == (pytest.approx(tx), pytest.approx(ty))
    assert sol.residual == pytest.approx(0.0, abs=1e-6) and sol.rank == 3
    with pytest.raises(ValueError):
        solve(x[:2], y[:2], np.ones(2))


def test_three_nodes_is_determined_with_zero_error() -> None:
    x, y = np.array([0.0, 300.0, 0.0]), np.array([0.0, 0.0, 300.0])
    r2 = np.array([1.0e4, 9.0e4, 4.0e4])  # inconsistent ranges: still an exact fit of 3 equations
    assert solve(x, y, r2).residual == pytest.approx(0.0, abs=1e-6)


def test_three_node_iteration_does_not_win_over_four() -> None:
    from rssiloc.services.estimator.paper import Iteration

    idx = np.zeros(0, dtype=np.intp)
    it3 = Iteration(1, 0.0, 0.0, 0.0, 3, 3, 50, idx)
    it4 = Iteration(2, 5.0, 5.0, 123.0, 4, 4, 100, idx)
    track = PaperTrack(PaperParams())
    assert track.add(it3) is it3  # provisional while nothing has 4 nodes
    assert track.add(it4) is it4  # a 4-node system beats a 0-error 3-node one
    literal = PaperTrack(PaperParams(min_nodes=3))
    literal.add(it3)
    assert literal.add(it4) is it3  # the literal reading locks on the determined system


@pytest.mark.parametrize("lat,lon", SITES)
def test_svd_noiseless_at_100m_within_5m(lat: float, lon: float) -> None:
    f = flight(lat, lon, n=800, height_m=100.0)
    frame = LocalFrame.centred_on(f.lat, f.lon)
    x, y = frame.to_local(f.lat, f.lon)
    sol = svd_estimate(x, y, f.rel_alt_m, f.rssi_dbm, -40.0, 100.0, 2.0)
    elat, elon = frame.to_geodetic([sol.x], [sol.y])
    assert float(geodesic_distance_m(elat[0], elon[0], lat, lon)) < 5.0


@pytest.mark.parametrize("lat,lon", SITES)
def test_paper_noiseless_at_100m_within_40m(lat: float, lon: float) -> None:
    f = flight(lat, lon, n=1000, height_m=100.0)
    frame = LocalFrame(float(f.lat[0]), float(f.lon[0]))
    x, y = frame.to_local(f.lat, f.lon)
    params = PaperParams()
    track = PaperTrack(params)
    for i in range(1, 1000 // 50 + 1):
        n = 50 * i
        dmax = max_pairwise_haversine_m(f.lat[:n], f.lon[:n], x[:n], y[:n])
        track.add(paper_iteration(x[:n], y[:n], f.rel_alt_m[:n], f.rssi_dbm[:n], dmax, i, PathLoss(-40.0, 100.0, 2.0),
                                  params))
    assert track.best is not None and track.best.n_nodes >= 4
    elat, elon = frame.to_geodetic([track.best.x], [track.best.y])
    assert float(geodesic_distance_m(elat[0], elon[0], lat, lon)) < 40.0


@pytest.mark.parametrize("lat,lon", SITES)
def test_hull_diameter_equals_brute_force(lat: float, lon: float) -> None:
    rng = np.random.default_rng(3)
    frame = LocalFrame(lat, lon)
    la, lo = frame.to_geodetic(rng.uniform(-2000, 2000, 400), rng.uniform(-1500, 1500, 400))
    x, y = frame.to_local(la, lo)
    brute = haversine_m(la[:, None], lo[:, None], la[None, :], lo[None, :]).max()
    assert max_pairwise_haversine_m(la, lo, x, y) == pytest.approx(brute, rel=1e-9)
    # collinear points: no 2-D hull, the extremes along the line
    lx = np.linspace(0, 1000, 50)
    la2, lo2 = frame.to_geodetic(lx, np.zeros(50))
    assert max_pairwise_haversine_m(la2, lo2, lx, np.zeros(50)) == pytest.approx(1000.0, rel=1e-2)


def test_select_nodes_strongest_and_threshold() -> None:
    rng = np.random.default_rng(0)
    centres = np.array([[0, 0], [1000, 0], [0, 1000]], dtype=float)
    sizes = [30, 30, 5]
    pts = np.vstack([c + rng.normal(0, 20, (m, 2)) for c, m in zip(centres, sizes, strict=True)])
    rssi = rng.uniform(-90, -60, len(pts))
    idx = select_nodes(pts[:, 0], pts[:, 1], rssi, 3, r_thresh=5, seed=0)
    assert idx.size == 2  # the 5-member cluster has no more than r_thresh members
    for i in idx:
        group = slice(0, 30) if i < 30 else slice(30, 60)
        assert rssi[i] == rssi[group].max()


def test_fit_pathloss_recovers_parameters_and_prior_fallback() -> None:
    rng = np.random.default_rng(5)
    d = rng.uniform(80, 900, 400)
    r = distance_to_rssi(d, -42.0, 100.0, 2.4) + rng.normal(0, 2.0, d.size)
    fit = fit_pathloss(d, r)
    assert not fit.n_from_prior
    assert abs(fit.p0_dbm + 42.0) < 4 * fit.p0_se_db and fit.n_se is not None and abs(fit.n - 2.4) < 4 * fit.n_se
    assert fit.sigma_db == pytest.approx(2.0, rel=0.15)
    d_flat = rng.uniform(299, 301, 200)  # a loiter centred on the beacon: one range
    flat = fit_pathloss(d_flat, distance_to_rssi(d_flat, -42.0, 100.0, 2.4), n_prior=2.4)
    assert flat.n_from_prior and flat.n == 2.4 and flat.p0_dbm == pytest.approx(-42.0, abs=0.01)


def test_detect_first_loiter_after_straight_leg() -> None:
    straight_x = np.linspace(-2000, -300, 85)
    cx, cy = circle_xy(120, 300.0, turns=2.0)  # 20 m/s -> ~31 s per ... 60 samples per turn
    x = np.concatenate((straight_x, cx - 300 + 300, np.linspace(300, 2000, 80)))
    y = np.concatenate((np.full(85, -300.0), cy, np.full(80, 0.0)))
    t = np.arange(x.size, dtype=float)
    lo = detect_first_loiter(t, x, y)
    assert lo is not None
    assert lo.radius_m == pytest.approx(300.0, rel=0.05) and lo.direction == 1 and lo.turns >= 1.0
    assert 80 <= lo.start <= 90 and 195 <= lo.end <= 210
    assert detect_first_loiter(t[:85], x[:85], y[:85]) is None  # a straight leg is no loiter

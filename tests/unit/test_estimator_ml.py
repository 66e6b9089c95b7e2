"""The ml estimator: its pieces (dedup, limits, airborne, 95% radius), accuracy, censoring, covariance, engine."""

from __future__ import annotations

import numpy as np
import pytest

from rssiloc.services.estimator.engine import EngineConfig, Estimator
from rssiloc.services.estimator.ml import Readings, ml_estimate, weak_prior
from rssiloc.services.estimator.ml.censoring import censored_flags, detect_limits
from rssiloc.services.estimator.ml.dedup import merge_repeated
from rssiloc.services.estimator.ml.segments import airborne_mask
from rssiloc.services.estimator.ml.uncertainty import circle_probability, inside_ellipse, radius_for
from rssiloc.services.estimator.pathloss import distance_to_rssi
from rssiloc.services.runtime.geo.frame import geodesic_distance_m
from tests.support.synthetic import flight, lawnmower_xy

TX = (40.806, 29.359)


def survey(n: int = 800, sigma: float = 0.0, seed: int = 0, p0: float = -40.0, n_exp: float = 2.0,
           offset: tuple[float, float] = (120.0, -80.0)) -> tuple[np.ndarray, ...]:
    x, y = lawnmower_xy(n, 1500.0)
    x, y = x + offset[0], y + offset[1]
    dz = np.full(n, 100.0)
    r = distance_to_rssi(np.sqrt(x * x + y * y + dz * dz), p0, 100.0, n_exp)
    r = r + np.random.default_rng(seed).normal(0.0, sigma, n) if sigma else r
    return x, y, dz, r


def test_merge_repeated_averages_in_db_and_keeps_flight_order() -> None:
    x = np.array([5.0, 5.0, 1.0, 1.0, 1.0, 7.0])
    y = np.zeros(6)
    m = merge_repeated(x, y, np.full(6, 40.0), np.array([-50.0, -52.0, -60.0, -61.0, -62.0, -70.0]))
    assert m.x.tolist() == [5.0, 1.0, 7.0]
    assert m.rssi_dbm.tolist() == [-51.0, -61.0, -70.0] and m.count.tolist() == [2, 3, 1]


def test_limits_detect_a_saturated_ceiling_not_one_strong_reading() -> None:
    r = np.concatenate((np.linspace(-90, -20, 500), np.full(20, -10.0)))
    lim = detect_limits(r)
    assert lim.ceiling_dbm == -10.0 and lim.floor_dbm is None
    hi, lo = censored_flags(r, lim)
    assert hi.sum() == 20 and not lo.any()
    assert detect_limits(np.linspace(-90, -20, 500)).ceiling_dbm is None


def test_airborne_drops_take_off_and_landing() -> None:
    dz = np.concatenate((np.zeros(60), np.linspace(0, 40, 20), np.full(500, 40.0), np.linspace(40, 0, 20)))
    keep = airborne_mask(dz)
    assert keep[80:580].all() and not keep[:60].any() and keep.sum() < 560


def test_radius95_isotropic_closed_form_and_anisotropic_probability() -> None:
    s = 7.0
    assert radius_for(np.eye(2) * s * s) == pytest.approx(np.sqrt(-2 * np.log(0.05)) * s, rel=1e-5)
    cov = np.array([[400.0, 120.0], [120.0, 50.0]])
    rng = np.random.default_rng(1)
    pts = rng.multivariate_normal([0, 0], cov, 200_000)
    r = radius_for(cov)
    assert np.mean(np.hypot(pts[:, 0], pts[:, 1]) <= r) == pytest.approx(0.95, abs=0.003)
    assert circle_probability(cov, r) == pytest.approx(0.95, abs=1e-6)
    assert inside_ellipse([1.0, 1.0], cov) and not inside_ellipse([100.0, 0.0], cov)


def test_exact_data_recovers_position_p0_and_n_without_calibration() -> None:
    x, y, dz, r = survey()
    s = ml_estimate(Readings(x, y, dz, r), weak_prior())
    assert np.hypot(s.x, s.y) < 0.5
    assert s.p0_dbm == pytest.approx(-40.0, abs=0.05) and s.n == pytest.approx(2.0, abs=0.01)
    assert s.radius95_m < 1.0


def test_transmitter_outside_the_survey_is_found_by_the_grid() -> None:
    x, y, dz, r = survey(sigma=1.0, seed=3, offset=(1100.0, 300.0))  # tx 350 m outside the box
    s = ml_estimate(Readings(x, y, dz, r), weak_prior())
    assert np.hypot(s.x, s.y) < 60.0


def test_saturated_readings_are_censored_not_fitted() -> None:
    x, y, dz, r = survey(sigma=2.0, seed=4)
    ceiling = float(np.quantile(r, 0.9))  # the strongest 10% clip: the range near the tx would read long
    clipped = np.minimum(r, ceiling)
    s = ml_estimate(Readings(x, y, dz, clipped), weak_prior())
    assert s.n_censored > 0
    assert np.hypot(s.x, s.y) < 25.0 and s.n == pytest.approx(2.0, abs=0.2)


def test_repeated_positions_do_not_shrink_the_covariance() -> None:
    x, y, dz, r = survey(400, sigma=3.0, seed=5)
    one = ml_estimate(Readings(x, y, dz, r), weak_prior())
    rep = ml_estimate(Readings(np.repeat(x, 10), np.repeat(y, 10), np.repeat(dz, 10), np.repeat(r, 10)), weak_prior())
    assert rep.n_used == one.n_used == 400
    assert rep.radius95_m == pytest.approx(one.radius95_m, rel=0.01)


def test_outliers_are_down_weighted() -> None:
    x, y, dz, r = survey(sigma=2.0, seed=6)
    bad = r.copy()
    bad[::25] -= 30.0  # 4% of readings in deep NLOS
    s = ml_estimate(Readings(x, y, dz, bad), weak_prior())
    assert np.hypot(s.x, s.y) < 25.0


def test_seeded_coverage_of_the_95_ellipse() -> None:
    """30 seeded iid-shadowing runs; tolerance: at least 26/30 inside (binomial 95% at n=30 gives >= 26 with ~97%
    probability; the inflation measured for correlated shadowing makes iid runs over-cover, never under)."""
    inside = 0
    for seed in range(30):
        x, y, dz, r = survey(300, sigma=4.0, seed=100 + seed)
        s = ml_estimate(Readings(x, y, dz, r), weak_prior())
        inside += inside_ellipse([s.x, s.y], s.cov_xy)
    assert inside >= 26


def test_engine_ml_needs_no_calibration_and_fills_the_covariance() -> None:
    f = flight(*TX, n=400, sigma_db=2.0, seed=7)
    eng = Estimator(EngineConfig(methods=("ml", "svd")))
    ests = [e for s in f.samples() for e in eng.on_sample(s).estimates]
    assert ests and all(e.method == "ml" for e in ests)  # svd waits for a calibration, ml does not
    last = ests[-1]
    assert last.n_samples == 400 and last.calibration_source == "ml-self"
    assert last.radius95_m is not None and last.cov_ee_m2 is not None and last.cov_nn_m2 is not None
    assert last.cov_ee_m2 > 0 and last.cov_nn_m2 > 0
    assert float(geodesic_distance_m(last.lat, last.lon, *TX)) < 30.0


def test_engine_fuses_two_vehicles_into_one_estimate() -> None:
    f = flight(*TX, n=400, sigma_db=2.0, seed=8)
    samples = f.samples()
    a = [s for s in samples[0::2]]
    b = [type(s)(s.t_ns, "2", s.channel, s.lat, s.lon, s.alt_m, s.rel_alt_m, s.rssi_dbm) for s in samples[1::2]]
    eng = Estimator(EngineConfig(methods=("ml",), fuse="fleet"))
    ests = [e for s in (x for pair in zip(a, b, strict=True) for x in pair) for e in eng.on_sample(s).estimates]
    assert {e.vehicle for e in ests} == {"fleet"} and ests[-1].n_samples == 400
    assert float(geodesic_distance_m(ests[-1].lat, ests[-1].lon, *TX)) < 30.0

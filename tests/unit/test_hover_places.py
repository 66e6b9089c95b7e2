"""The hover trap (issue 15 item 7): readings taken at one place share one shadowing value, so ml merges a visit to a
place into one effective reading (ml/dedup.merge_places, the cell from dedup.place_size_m) and a hover of hundreds of
readings moves the estimate no more than one reading there would."""

from __future__ import annotations

import numpy as np
import pytest

from rssiloc.services.estimator.ml import MLSolution, Readings, ml_estimate, weak_prior
from rssiloc.services.estimator.ml.dedup import PLACE_M, SAME_POSITION_M, merge_places, place_size_m
from rssiloc.services.estimator.pathloss import distance_to_rssi
from tests.support.synthetic import lawnmower_xy


def test_a_visit_to_a_cell_is_one_reading_and_a_revisit_after_the_gap_another() -> None:
    x = np.array([0.5, 1.0, 1.5, 20.0, 40.0, 1.2, 60.0])
    y = np.zeros(7)
    dz = np.full(7, 40.0)
    r = np.array([-50.0, -52.0, -54.0, -60.0, -61.0, -70.0, -65.0])
    m = merge_places(x, y, dz, r, place_m=5.0, gap_samples=2)
    # samples 0-2 share a cell and are consecutive: one reading (mean dB at the mean position); sample 5 is back in
    # that cell 3 samples after its last visit (> gap 2): a new visit, a reading of its own, in flight order
    assert m.count.tolist() == [3, 1, 1, 1, 1]
    assert m.x.tolist() == [1.0, 20.0, 40.0, 1.2, 60.0]
    assert m.rssi_dbm.tolist() == [-52.0, -60.0, -61.0, -70.0, -65.0]
    assert m.first.tolist() == [0, 3, 4, 5, 6]
    # within the gap the return is the same visit
    assert merge_places(x, y, dz, r, place_m=5.0, gap_samples=3).count.tolist() == [4, 1, 1, 1]


def test_singletons_keep_their_exact_values_and_censoring_is_a_fraction() -> None:
    rng = np.random.default_rng(0)
    x, y, dz, r = (rng.normal(0.0, 500.0, 50) for _ in range(4))
    m = merge_places(x, y, dz, r, place_m=1.0)
    assert np.array_equal(m.x, x) and np.array_equal(m.y, y) and np.array_equal(m.dz, dz)
    assert np.array_equal(m.rssi_dbm, r) and np.array_equal(m.first, np.arange(50))
    c = merge_places(np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4), np.array([True, False, True, True]))
    assert c.count.tolist() == [4] and c.censored_frac.tolist() == [0.75]


def test_the_cell_is_as_wide_as_the_model_is_flat_against_the_noise() -> None:
    dz = np.full(500, 40.0)
    # a smooth low-noise stream (AERPAW's 30 Hz power: consecutive readings equal): exact repeats only
    assert place_size_m(np.repeat(np.linspace(-60, -80, 50), 10), dz, 3.0) == SAME_POSITION_M
    noisy = np.random.default_rng(1).normal(-70.0, 4.0, 500)
    assert place_size_m(noisy, np.full(500, 100.0), 3.0) == PLACE_M  # 4 dB of noise 100 m up: 7.7 m, capped
    # 0.5 dB of noise at 40 m: 0.25 * 0.5 / (10 * 3 / ln 10 / 40) = 0.38 m
    mild = np.random.default_rng(2).normal(-70.0, 0.5, 2000)
    assert place_size_m(mild, dz, 3.0) == pytest.approx(0.25 * 0.5 / (30.0 / np.log(10.0) / 40.0), rel=0.1)


def hover_fit(seed: int, k: int, mean_only: bool = False) -> MLSolution:
    """ml on a 400-reading lawnmower (iid 4 dB shadowing, 100 m up) then k readings hovering at its last point:
    one shared shadowing value (+8 dB: 2 sigma), 1 dB fading each, 0.7 m GPS jitter; `mean_only`: the hover as one
    reading, its mean dB at its mean position."""
    rng = np.random.default_rng(seed)
    x, y = lawnmower_xy(400, 1500.0)
    x, y = x + 120.0, y - 80.0
    h = np.full(x.size, 100.0)
    r = distance_to_rssi(np.sqrt(x * x + y * y + h * h), -40.0, 100.0, 2.0) + rng.normal(0.0, 4.0, x.size)
    px, py = x[-1], y[-1]
    hx, hy, hh = px + rng.normal(0.0, 0.7, k), py + rng.normal(0.0, 0.7, k), 100.0 + rng.normal(0.0, 0.5, k)
    hr = distance_to_rssi(np.sqrt(px * px + py * py + 1e4), -40.0, 100.0, 2.0) + 8.0 + rng.normal(0.0, 1.0, k)
    if mean_only:
        hx, hy, hh, hr = (np.array([v.mean()]) for v in (hx, hy, hh, hr))
    xs, ys, hs, rs = (np.concatenate(v) for v in ((x, hx), (y, hy), (h, hh), (r, hr)))
    return ml_estimate(Readings(xs, ys, hs, rs, sample_interval_s=1.0), weak_prior())


@pytest.mark.timeout(60)
@pytest.mark.parametrize("seed", range(4))
def test_a_hover_moves_the_estimate_no_more_than_one_reading_there(seed: int) -> None:
    one = hover_fit(seed, 1)
    as_mean = hover_fit(seed, 250, mean_only=True)
    for k in (50, 250):
        hov = hover_fit(seed, k)
        # measured before the merge (one 1 cm repeat rule): 50 readings moved seed 3's estimate 697 m (12 r95s) and
        # 250 moved every seed 15-32 m, its r95 1.3-1.8x; after: <= 7 m and r95 within 15%
        assert np.hypot(hov.x - one.x, hov.y - one.y) <= 0.15 * one.radius95_m
        assert hov.radius95_m <= 1.2 * one.radius95_m
        # the hover is (almost) one reading: its mean as one reading gives (almost) the same fit
        assert np.hypot(hov.x - as_mean.x, hov.y - as_mean.y) <= 0.15 * one.radius95_m
        assert hov.n_used <= one.n_used + 8  # 0.7 m of GPS jitter spreads it over a few 5 m cells at most

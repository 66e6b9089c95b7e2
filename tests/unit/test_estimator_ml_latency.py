"""The ml estimator's power-latency self-calibration (latency.py) and its elevation-pattern term (tilt)."""

from __future__ import annotations

import numpy as np
import pytest

from rssiloc.services.estimator.ml import FitOptions, Prior, Readings, ml_estimate, weak_prior
from rssiloc.services.estimator.ml.latency import best_lag, shift
from tests.support.synthetic import lawnmower_xy

POS_REPEAT = 10  # a 30 Hz receiver against a 3 Hz GPS, as on the AERPAW runs


def held_survey(n_fix: int = 300, lag: int = 0, tilt: float = 0.0, sigma: float = 0.3, seed: int = 0,
                offset: tuple[float, float] = (60.0, -40.0)) -> tuple[np.ndarray, ...]:
    """A 40 m-high survey whose fixes repeat POS_REPEAT times; the power read `lag` samples late (power i is the
    value at position i - lag); free space (n = 2) plus tilt * 10 log10(cos^2 el). Transmitter at the origin."""
    fx, fy = lawnmower_xy(n_fix, 400.0)
    fx, fy = fx + offset[0], fy + offset[1]
    # a smooth true path, sampled at 30 Hz; the logged position holds each 3 Hz fix
    t = np.arange(n_fix * POS_REPEAT) / POS_REPEAT
    tx, ty = np.interp(t, np.arange(n_fix), fx), np.interp(t, np.arange(n_fix), fy)
    dz = np.full(t.size, 40.0)
    h2 = tx * tx + ty * ty
    d2 = h2 + dz * dz
    truth_power = 30.0 - 10.0 * np.log10(d2 / 1e4) + tilt * 10.0 * np.log10(np.maximum(h2 / d2, 0.03))
    r = np.roll(truth_power, lag)  # read late: reading i is the power at sample i - lag
    r[:lag] = truth_power[0]
    r = r + np.random.default_rng(seed).normal(0.0, sigma, t.size)
    hold = (np.arange(t.size) // POS_REPEAT) * POS_REPEAT
    return tx[hold], ty[hold], dz, r


def test_shift_pairs_later_readings_with_earlier_positions() -> None:
    x = np.arange(5.0)
    sx, _sy, _sz, sr = shift(x, x, x, x * 10, 2)
    assert sx.tolist() == [0.0, 1.0, 2.0] and sr.tolist() == [20.0, 30.0, 40.0]


def test_best_lag_finds_a_known_latency_and_keeps_zero_without_one() -> None:
    def scale(x: np.ndarray, y: np.ndarray, dz: np.ndarray, r: np.ndarray) -> float:
        return float(abs(r[0] - 3.0 * x[0]) + 1.0)  # exact only when reading i pairs with position i - 60

    x = np.arange(1000.0)
    lag, s, s0 = best_lag(x, x, x, np.roll(3.0 * x, 60), scale)
    assert lag == 60 and s < s0
    assert best_lag(x, x, x, 3.0 * x, scale)[0] == 0


def test_ml_self_calibrates_a_five_second_latency() -> None:
    x, y, dz, r = held_survey(lag=150)
    late = ml_estimate(Readings(x, y, dz, r), weak_prior())
    naive = ml_estimate(Readings(x, y, dz, r), weak_prior(), FitOptions(estimate_lag=False))
    assert abs(late.lag - 150) <= 30
    err, err_naive = np.hypot(late.x, late.y), np.hypot(naive.x, naive.y)
    assert err < 3.0 and err < 0.5 * err_naive


def test_ml_keeps_lag_zero_on_a_stream_without_latency() -> None:
    x, y, dz, r = held_survey(lag=0, seed=3)
    s = ml_estimate(Readings(x, y, dz, r), weak_prior())
    assert s.lag == 0 and np.hypot(s.x, s.y) < 3.0


@pytest.mark.parametrize("tilt", [0.0, 1.5])
def test_ml_fits_the_elevation_pattern(tilt: float) -> None:
    x, y, dz, r = held_survey(tilt=tilt, seed=5)
    s = ml_estimate(Readings(x, y, dz, r), weak_prior())
    assert s.tilt == pytest.approx(tilt, abs=0.3)
    # the held fixes alone put a few metres of along-track error in (half a fix step)
    assert s.n == pytest.approx(2.0, abs=0.2) and np.hypot(s.x, s.y) < 6.0
    if tilt:  # the same fit with the pattern pinned at 0 (an isotropic model) does worse
        w = weak_prior()
        iso = ml_estimate(Readings(x, y, dz, r), Prior(w.p0_dbm, w.p0_sd_db, w.n, w.n_sd, 0.0, 1e-3))
        assert np.hypot(iso.x, iso.y) > np.hypot(s.x, s.y)

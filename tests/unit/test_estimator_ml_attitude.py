"""ml with the aircraft's attitude: the receive dipole's pattern is modelled, not left as shadowing; samples without
attitude fall back to the elevation-only term; the attitude rides through the track and the CSV loader."""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from rssiloc.services.estimator.ml import FitOptions, Readings, ml_estimate, weak_prior
from rssiloc.services.estimator.pathloss import distance_to_rssi
from rssiloc.services.estimator.track import Track
from rssiloc.services.offline.loaders import load_csv
from rssiloc.services.simulator.channel import Link, antenna_gain_db

G = 9.81


def banked_loiters(seed: int, sigma: float = 1.5) -> tuple[np.ndarray, ...]:
    """Four clockwise loiters (radius 100 m, 20 m/s: a 22 deg bank) around a transmitter at the origin, 100 m up;
    the readings carry the body-z dipole's gain as the simulator computes it. Returns x, y, dz, rssi, att (N, 3)."""
    v, radius = 20.0, 100.0
    bank = math.atan(v * v / (G * radius))
    xs, ys, atts = [], [], []
    for cx, cy in ((260.0, 180.0), (-240.0, 220.0), (-200.0, -260.0), (230.0, -210.0)):
        a = np.linspace(0.0, 4 * np.pi, 157, endpoint=False)  # two turns, no position repeated
        xs.append(cx + radius * np.sin(a))
        ys.append(cy + radius * np.cos(a))
        heading = a + np.pi / 2  # clockwise from north: the tangent
        atts.append(np.column_stack((np.full(a.size, bank), np.zeros(a.size), heading)))
    x, y, att = np.concatenate(xs), np.concatenate(ys), np.vstack(atts)
    dz = np.full(x.size, 100.0)
    link = Link(channel=0, x=0.0, y=0.0, height_m=0.0, p0_dbm=-40.0, n=2.2, sigma_db=0.0, shadowing_corr_m=10.0)
    gain = antenna_gain_db(link, x, y, dz, att[:, 0], att[:, 1], att[:, 2])
    r = distance_to_rssi(np.sqrt(x * x + y * y + dz * dz), -40.0, 100.0, 2.2) + gain
    r = r + np.random.default_rng(seed).normal(0.0, sigma, x.size)
    return x, y, dz, r, att


def test_attitude_pattern_is_modelled_and_beats_the_elevation_term() -> None:
    with_att, without = [], []
    for seed in range(4):
        x, y, dz, r, att = banked_loiters(seed)
        a = ml_estimate(Readings(x, y, dz, r, attitude_rad=att), weak_prior(), FitOptions(estimate_lag=False))
        b = ml_estimate(Readings(x, y, dz, r), weak_prior(), FitOptions(estimate_lag=False))
        assert a.attitude_pattern and not b.attitude_pattern
        assert a.tilt == pytest.approx(1.0, abs=0.15)  # the data confirm the dipole as mounted
        assert a.sigma_db == pytest.approx(1.5, rel=0.15)  # what is left is the noise, not the pattern
        assert b.tilt > 3.0  # without the attitude the elevation term strains (unphysically) to absorb the bank
        with_att.append(math.hypot(a.x, a.y))
        assert with_att[-1] < a.radius95_m
        without.append(math.hypot(b.x, b.y))
    # seeded, 4 runs of 628 samples at 1.5 dB: with the pattern 3.6-5.8 m (each inside its 95% circle); without it
    # the bank-dependent gain biases the fit (4.7-12.3 m, median 2.4x worse on these seeds, 2 of 4 outside their
    # own 95% circle)
    assert np.median(without) > 2.0 * np.median(with_att)


def test_without_enough_attitude_the_elevation_term_is_used() -> None:
    x, y, dz, r, att = banked_loiters(0)
    att[: int(0.6 * x.size)] = np.nan  # 40 % known: below MIN_ATTITUDE_FRAC
    sol = ml_estimate(Readings(x, y, dz, r, attitude_rad=att), weak_prior(), FitOptions(estimate_lag=False))
    assert not sol.attitude_pattern and math.isfinite(sol.x)


def test_track_keeps_attitude_per_sample() -> None:
    tr = Track()
    tr.append(1, 40.8, 29.36, 100.0, -60.0, (0.1, 0.0, -1.0))
    tr.append(2, 40.8, 29.361, 100.0, -61.0)
    tr.extend([3, 4], [40.8, 40.8], [29.362, 29.363], [100.0, 100.0], [-62.0, -63.0],
              [[0.2, 0.01, 1.0], [0.3, 0.0, 2.0]])
    tr.extend([5], [40.8], [29.364], [100.0], [-64.0])
    a = tr.attitude_rad
    assert a.shape == (5, 3) and a[0].tolist() == [0.1, 0.0, -1.0] and a[3].tolist() == [0.3, 0.0, 2.0]
    assert np.isnan(a[1]).all() and np.isnan(a[4]).all()


def test_csv_attitude_columns(tmp_path: Path) -> None:
    p = tmp_path / "f.csv"
    p.write_text("time_s,lat,lon,alt_m,channel,rssi_dbm,roll_deg,pitch_deg,yaw_deg\n"
                 "1.0,40.8,29.36,100,0,-60,25.5,-2,350\n"
                 "2.0,40.8,29.36,100,0,-61,,,\n"
                 "3.0,40.8,29.36,100,0,-62,400,0,0\n"
                 "4.0,40.8,29.36,100,0,-63,x,0,0\n")
    out = load_csv(p)
    assert [s.rssi_dbm for s in out.samples] == [-60.0, -61.0, -62.0, -63.0]  # every reading kept
    assert (out.samples[0].roll_deg, out.samples[0].pitch_deg, out.samples[0].yaw_deg) == (25.5, -2.0, 350.0)
    assert all(s.roll_deg is None for s in out.samples[1:])
    assert out.rejected == Counter({"bad_attitude": 2})
    plain = tmp_path / "plain.csv"  # no attitude columns at all: a reading, nothing counted
    plain.write_text("time_s,lat,lon,alt_m,rssi_dbm\n1,40.8,29.3,5,-50\n")
    got = load_csv(plain)
    assert got.columns.n == 1 and got.samples[0].roll_deg is None and not got.rejected

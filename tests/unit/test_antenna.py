"""The receive dipole's gain (services/estimator/ml/antenna.py) against the simulator's own implementation, its
gradient against finite differences, and its closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from rssiloc.services.estimator.ml.antenna import FLOOR_DB, body_z_ned, dipole_gain_db
from rssiloc.services.simulator.channel import Link, antenna_gain_db


def test_agrees_with_the_simulators_pattern_above_the_floor() -> None:
    rng = np.random.default_rng(3)
    n = 5000
    x, y = rng.uniform(-800, 800, n), rng.uniform(-800, 800, n)
    h = rng.uniform(30, 300, n)
    roll, pitch, yaw = rng.uniform(-0.8, 0.8, n), rng.uniform(-0.3, 0.3, n), rng.uniform(-np.pi, np.pi, n)
    link = Link(channel=0, x=120.0, y=-40.0, height_m=1.5, p0_dbm=-40.0, n=2.0, sigma_db=0.0,
                shadowing_corr_m=10.0)
    sim = antenna_gain_db(link, x, y, h, roll, pitch, yaw)  # independent code: the simulator's channel model
    ours = dipole_gain_db(*body_z_ned(roll, pitch, yaw), link.x - x, link.y - y, h - link.height_m)[0]
    live = sim > FLOOR_DB + 0.1
    assert live.mean() > 0.9
    np.testing.assert_allclose(ours[live], sim[live], atol=1e-6)
    assert np.all(ours[~live] >= FLOOR_DB - 1e-9)


def test_closed_forms() -> None:
    zn, ze, zd = body_z_ned(np.zeros(3), np.zeros(3), np.zeros(3))  # level: the axis points down
    np.testing.assert_allclose(np.column_stack((zn, ze, zd)), [[0, 0, 1]] * 3, atol=1e-12)
    # level flight, transmitter on the horizon: broadside, 0 dB; straight below: the null, floored
    g = dipole_gain_db(zn, ze, zd, np.array([1000.0, 0.0, 300.0]), np.array([0.0, 0.0, 400.0]),
                       np.array([1e-6, 100.0, 500.0]))[0]
    assert g[0] == pytest.approx(0.0, abs=1e-6) and g[1] == pytest.approx(FLOOR_DB)
    # 45 deg below the horizon: cos a = sin 45, G = cos^2(pi/2 * 0.7071) / 0.5
    expect = 10 * np.log10(np.cos(np.pi / 2 * np.sqrt(0.5)) ** 2 / 0.5)
    assert g[2] == pytest.approx(expect, abs=1e-9)
    # heading north in a 30 deg right bank the body z axis tilts west (0, -sin 30, cos 30): a transmitter below on
    # the inside of the turn (east) comes near broadside, its mirror image outside falls toward the null
    zr = body_z_ned(np.array([np.radians(30.0)]), np.zeros(1), np.zeros(1))
    np.testing.assert_allclose(np.concatenate(zr), [0.0, -0.5, np.sqrt(0.75)], atol=1e-12)
    inside = dipole_gain_db(*zr, np.array([150.0]), np.array([0.0]), np.array([100.0]))[0][0]
    outside = dipole_gain_db(*zr, np.array([-150.0]), np.array([0.0]), np.array([100.0]))[0][0]
    assert inside > -0.1 and outside < inside - 8.0


def test_gradient_matches_finite_differences() -> None:
    rng = np.random.default_rng(8)
    n = 400
    axis = body_z_ned(rng.uniform(-0.7, 0.7, n), rng.uniform(-0.2, 0.2, n), rng.uniform(-3, 3, n))
    x, y, dz = rng.uniform(-500, 500, n), rng.uniform(-500, 500, n), rng.uniform(40, 200, n)
    tx, ty = 35.0, -60.0
    g, ge, gn = dipole_gain_db(*axis, tx - x, ty - y, dz, with_gradient=True)
    assert ge is not None and gn is not None
    h = 1e-4
    fe = (dipole_gain_db(*axis, tx + h - x, ty - y, dz)[0] - dipole_gain_db(*axis, tx - h - x, ty - y, dz)[0]) / 2 / h
    fn = (dipole_gain_db(*axis, tx - x, ty + h - y, dz)[0] - dipole_gain_db(*axis, tx - x, ty - h - y, dz)[0]) / 2 / h
    live = g > FLOOR_DB + 0.5  # the floor is flat: zero gradient by construction
    np.testing.assert_allclose(ge[live], fe[live], rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(gn[live], fn[live], rtol=1e-4, atol=1e-7)


def test_float32_working_precision_agrees_and_refuses_a_gradient() -> None:
    rng = np.random.default_rng(5)
    n = 20000
    axis = body_z_ned(rng.uniform(-0.8, 0.8, n), rng.uniform(-0.3, 0.3, n), rng.uniform(-np.pi, np.pi, n))
    dx, dy, dz = rng.uniform(-3000, 3000, n), rng.uniform(-3000, 3000, n), rng.uniform(20, 400, n)
    g64 = dipole_gain_db(*axis, dx, dy, dz)[0]
    g32 = dipole_gain_db(*axis, dx, dy, dz, dtype=np.float32)[0]
    assert g32.dtype == np.float64  # computed in float32, handed back in float64
    np.testing.assert_allclose(g32, g64, atol=1e-3)  # the grid search's tolerance is tenths of a dB
    with pytest.raises(ValueError):
        dipole_gain_db(*axis, dx, dy, dz, with_gradient=True, dtype=np.float32)

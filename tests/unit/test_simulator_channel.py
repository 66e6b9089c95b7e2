"""Radio channel: Friis, log-distance on slant range, Gudmundson shadowing, fading, antenna, NLOS patches."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rssiloc.services.simulator import channel as C
from rssiloc.services.simulator import plan as P
from rssiloc.services.simulator.flight import Airframe, Wind, fly


def _link(**kw: object) -> C.Link:
    base: dict[str, object] = dict(channel=0, x=0.0, y=0.0, height_m=1.5, p0_dbm=-50.0, n=2.7, sigma_db=4.0,
                                   shadowing_corr_m=30.0, fading="none")
    base.update(kw)
    return C.Link(**base)  # type: ignore[arg-type]


def test_friis_closed_form() -> None:
    # 433 MHz, 100 m: FSPL = 20 log10(4 pi d f / c) = 65.17 dB
    fspl = 20 * math.log10(4 * math.pi * 100.0 * 433e6 / C.C_LIGHT)
    assert fspl == pytest.approx(65.17, abs=0.01)
    assert C.friis_p0_dbm(10.0, 2.0, 3.0, 433e6, 100.0) == pytest.approx(15.0 - fspl)


def test_mean_power_uses_the_slant_range() -> None:
    link = _link(n=2.0, height_m=0.0)
    d = C.slant_range_m(link, np.array([300.0]), np.array([0.0]), np.array([400.0]))
    assert d[0] == pytest.approx(500.0)
    assert C.mean_power_dbm(link, d)[0] == pytest.approx(-50.0 - 20.0 * math.log10(5.0))


def test_long_straight_leg_recovers_n_and_sigma_within_10_percent() -> None:
    """Fly a 25 km straight leg away from the transmitter; regress RSSI on 10 log10(d): slope n, residual sigma."""
    n_true, sigma_true = 2.7, 4.0
    plan = P.Plan(P.Takeoff(100.0, 0.0), P.Loiter(0.0, 300.0, 150.0, 100.0, 0.0, first=True),
                  (P.Waypoint(0.0, 25_000.0, 100.0),), P.Land(0.0, 0.0, 0.0))
    tr = fly(plan, Airframe(), Wind(), np.random.default_rng(0), duration_s=1400.0)
    leg = (tr.leg == 2) & (tr.y > 300.0)
    x, y, h = tr.x[leg], tr.y[leg], tr.h[leg]
    fits = []
    for seed in range(3):
        link = _link(n=n_true, sigma_db=sigma_true, shadowing_corr_m=30.0)
        field = C.ShadowingField(link.sigma_db, link.shadowing_corr_m, np.random.default_rng(seed))
        poses = C.ReceiverPoses(x=x, y=y, h=h, roll=tr.roll[leg], pitch=tr.pitch[leg], yaw=tr.yaw[leg])
        p = C.received_power_dbm(link, field, np.random.default_rng(seed), poses)
        u = 10.0 * np.log10(C.slant_range_m(link, x, y, h) / link.d0_m)
        a = np.column_stack([np.ones_like(u), -u])
        (p0_fit, n_fit), *_ = np.linalg.lstsq(a, p, rcond=None)
        sigma_fit = float(np.std(p - a @ np.array([p0_fit, n_fit]), ddof=2))
        fits.append((n_fit, sigma_fit))
        assert n_fit == pytest.approx(n_true, rel=0.10)
        assert sigma_fit == pytest.approx(sigma_true, rel=0.10)
    assert len({round(f[0], 6) for f in fits}) == 3  # independent realisations


def test_shadowing_correlation_at_D_is_one_over_e() -> None:
    d_corr, sigma = 40.0, 5.0
    rng = np.random.default_rng(1)
    prods, sq = [], []
    for seed in range(60):
        field = C.ShadowingField(sigma, d_corr, np.random.default_rng(seed))
        x0 = rng.uniform(-5000, 5000, 400)
        y0 = rng.uniform(-5000, 5000, 400)
        ang = rng.uniform(0, 2 * np.pi, 400)
        a = field(x0, y0)
        b = field(x0 + d_corr * np.cos(ang), y0 + d_corr * np.sin(ang))
        prods.append(a * b)
        sq.append(a * a)
    rho = float(np.mean(prods) / np.mean(sq))
    assert rho == pytest.approx(math.exp(-1.0), abs=0.1)
    assert math.sqrt(float(np.mean(sq))) == pytest.approx(sigma, rel=0.1)


def test_shadowing_is_a_fixed_field_revisits_see_the_same_value() -> None:
    field = C.ShadowingField(4.0, 30.0, np.random.default_rng(0))
    x = np.array([10.0, 500.0, 10.0])
    y = np.array([20.0, -300.0, 20.0])
    v = field(x, y)
    assert v[0] == v[2] and v[0] != v[1]
    assert np.all(C.ShadowingField(0.0, 30.0, np.random.default_rng(0))(x, y) == 0.0)


@pytest.mark.parametrize("kind,k", [("rayleigh", 0.0), ("rician", 10.0)])
def test_fading_has_unit_mean_power_and_the_right_spread(kind: str, k: float) -> None:
    f = C.fading_db(_link(fading=kind, k_factor=k), np.random.default_rng(0), (200_000,))
    power = 10.0 ** (f / 10.0)
    assert power.mean() == pytest.approx(1.0, abs=0.01)
    # |h|^2 variance: 1 for Rayleigh (exponential), (1 + 2K)/(1 + K)^2 for Rician
    assert power.var() == pytest.approx((1 + 2 * k) / (1 + k) ** 2, rel=0.05)
    assert np.all(C.fading_db(_link(fading="none"), np.random.default_rng(0), (10,)) == 0.0)


def test_antenna_pattern_broadside_null_and_bank() -> None:
    link = _link()
    zero = np.zeros(1)
    far = C.antenna_gain_db(link, np.array([5000.0]), zero, np.array([1.5]), zero, zero, zero)
    below = C.antenna_gain_db(link, zero, zero, np.array([100.0]), zero, zero, zero)
    # transmitter 100 m east and 100 m below (45 deg): banking right (toward it, as in a loiter around it) turns
    # the dipole's broadside toward it; banking away turns the null toward it
    east = np.array([-100.0])
    level = C.antenna_gain_db(link, east, zero, np.array([100.0]), zero, zero, zero)
    banked = C.antenna_gain_db(link, east, zero, np.array([100.0]), np.array([0.5]), zero, zero)
    away = C.antenna_gain_db(link, east, zero, np.array([100.0]), np.array([-0.5]), zero, zero)
    assert far[0] == pytest.approx(0.0, abs=1e-6)
    assert below[0] == pytest.approx(-30.0)
    assert banked[0] > level[0] > away[0]


def test_nlos_patch_adds_its_loss_inside_and_nothing_outside() -> None:
    link = _link(nlos_patches=((100.0, 0.0, 50.0, 15.0),))
    loss = C.nlos_loss_db(link, np.array([100.0, 120.0, 400.0]), np.array([0.0, 0.0, 0.0]))
    assert loss.tolist() == [15.0, 15.0, 0.0]

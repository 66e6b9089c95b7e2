"""World families (services/simulator/worlds.py): seeded, paired with the scenario's flight, and each term's closed
form."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rssiloc.services.simulator import channel as C
from rssiloc.services.simulator import sensor as S
from rssiloc.services.simulator import worlds as W
from rssiloc.services.simulator.api import simulate
from rssiloc.services.simulator.scenarios import build, fence_xy

LINK = C.Link(channel=0, x=0.0, y=0.0, height_m=2.0, p0_dbm=-40.0, n=2.0, sigma_db=0.0, shadowing_corr_m=20.0)


@pytest.mark.parametrize("family", W.FAMILIES)
def test_a_world_is_a_function_of_its_seed(family: str) -> None:
    area = (0.0, 100.0, 200.0)
    assert W.draw(family, 7, area) == W.draw(family, 7, area)
    assert W.draw(family, 7, area) != W.draw(family, 8, area)


def test_an_unknown_family_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="unknown world family 'swamp'"):
        W.draw("swamp", 0, (0.0, 0.0, 1.0))


@pytest.mark.timeout(60)
@pytest.mark.parametrize("family", ["two-ray", "dropout"])
def test_the_flight_is_the_same_in_every_world(family: str) -> None:
    """Paired comparisons: the aircraft, its fixes and the transmitter's place do not depend on the family."""
    own, other = simulate(build("afar", 2), 2, 120.0), simulate(build("afar", 2, family), 2, 120.0)
    np.testing.assert_array_equal(own.fixes.lat, other.fixes.lat)
    assert (own.sim_truth.transmitters[0].lat, own.sim_truth.transmitters[0].lon) == \
           (other.sim_truth.transmitters[0].lat, other.sim_truth.transmitters[0].lon)
    assert not np.array_equal(np.nan_to_num(own.scans.rssi_dbm[:, 0]), np.nan_to_num(other.scans.rssi_dbm[:, 0]))
    assert other.sim_truth.world is not None and other.sim_truth.world["family"] == family
    assert own.sim_truth.world is None and "world" not in own.sim_truth.as_dict()


def test_two_ray_at_grazing_incidence_is_the_classic_d_to_the_fourth() -> None:
    """Far out, a horizontally polarised reflection is -1 and the field ratio is 2 k ht hr / d (the 4th-power law):
    doubling the range costs 6 dB more than the direct path alone does."""
    link = dataclasses.replace(LINK, ground_eps_r=15.0, polarisation="h", height_m=1.5)
    k = 2 * math.pi * link.freq_hz / C.C_LIGHT
    d = np.array([3000.0, 6000.0])
    h = np.full(2, 40.0)
    got = C.two_ray_gain_db(link, d, np.zeros(2), h)
    want = 20 * np.log10(2 * k * 1.5 * 40.0 / d)
    np.testing.assert_allclose(got, want, atol=0.5)
    assert got[0] - got[1] == pytest.approx(6.02, abs=0.2)


def test_two_ray_close_in_oscillates_about_the_direct_path() -> None:
    link = dataclasses.replace(LINK, ground_eps_r=15.0, polarisation="v", height_m=2.0)
    d = np.linspace(20.0, 300.0, 2000)
    g = C.two_ray_gain_db(link, d, np.zeros_like(d), np.full_like(d, 40.0))
    assert g.max() > 3.0 and g.min() < -5.0  # constructive and destructive ranges both occur
    assert np.all(g <= 20 * math.log10(2.0) + 1e-9)  # never more than both paths in phase


def test_the_transmitters_dipole_has_its_null_overhead() -> None:
    g = C.tx_pattern_gain_db(LINK, np.array([0.0, 1000.0]), np.zeros(2), np.array([100.0, 2.0]))
    assert g[0] == pytest.approx(-30.0)  # straight above: the floored null
    assert g[1] == pytest.approx(0.0, abs=1e-6)  # at the horizon: broadside


def test_a_second_shadowing_scale_adds_its_variance() -> None:
    link = dataclasses.replace(LINK, sigma_db=6.0, shadowing2_sigma_db=3.0, shadowing2_corr_m=150.0)
    rng = np.random.default_rng(1)
    fields = [C.shadowing_for(link, rng) for _ in range(200)]
    x = np.array([0.0, 5000.0])
    values = np.array([f(x, np.zeros(2)) for f in fields])
    assert values.std() == pytest.approx(math.hypot(6.0, 3.0), rel=0.15)  # 400 draws: within 15%


def test_the_receivers_agc_step_and_saturation() -> None:
    model = S.SensorModel(agc_threshold_dbm=-60.0, agc_step_db=5.0, ceiling_dbm=-45.0, step_db=1.0)
    got = S.quantise(np.array([-70.2, -59.6, -52.0, -30.0]), model)
    np.testing.assert_array_equal(got, [-70.0, -55.0, -47.0, -45.0])


def test_dropouts_lose_their_share_in_bursts() -> None:
    model = S.SensorModel(dropout_fraction=0.25, dropout_burst_s=10.0, dropout_seed=3)
    t = np.arange(1.0, 20_001.0)
    lost = S.dropped(t, model)
    assert lost.mean() == pytest.approx(0.25, abs=0.06)  # 20,000 s over 10 s bursts: ~2,000 bursts
    starts = np.flatnonzero(np.diff(lost.astype(int)) == 1)
    assert lost.sum() / max(starts.size, 1) > 3.0  # bursts, not single reports
    np.testing.assert_array_equal(lost, S.dropped(t, model))  # a pure function of the time
    assert not S.dropped(t, S.SensorModel()).any()


def test_outside_puts_the_transmitter_beyond_the_flight_box() -> None:
    for seed in range(5):
        sc = build("afar", seed, "outside")
        assert sc.world is not None
        pts = fence_xy(sc)
        x0, y0 = min(p[0] for p in pts), min(p[1] for p in pts)
        x1, y1 = max(p[0] for p in pts), max(p[1] for p in pts)
        tx = sc.targets[0]
        beyond = max(x0 - tx.x, tx.x - x1, y0 - tx.y, tx.y - y1)
        assert beyond >= sc.world.outside_m * 0.7 - 1e-6  # along the ray: at least the share across the edge

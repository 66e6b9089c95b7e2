"""The paper's sensor: window maximum at 1 Hz, 0.5 dB steps, clipped at -10 dBm, nothing below -120 dBm;
and the api's scans, CSV and truth built on it."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from rssiloc.services.runtime.geo.frame import geodesic_distance_m
from rssiloc.services.simulator.api import SimResult, simulate
from rssiloc.services.simulator.sensor import SensorModel, add_noise, quantise, window_max


def test_quantisation_and_clipping() -> None:
    m = SensorModel()
    q = quantise([-63.26, -63.24, -5.0, -10.2, -119.9, -120.24, -120.3, -150.0], m)
    assert q[:6].tolist() == [-63.5, -63.0, -10.0, -10.0, -120.0, -120.0]
    assert np.isnan(q[6]) and np.isnan(q[7])


def test_window_max_reports_the_maximum_of_each_full_window() -> None:
    reads = np.arange(25, dtype=float).reshape(25, 1) * -1.0  # 0, -1, ..., -24
    out = window_max(reads, 10)
    assert out[:, 0].tolist() == [0.0, -10.0]  # the trailing partial window is not reported


def test_noise_dominates_only_below_the_noise_floor() -> None:
    m = SensorModel()
    rng = np.random.default_rng(0)
    strong = add_noise(np.full(1000, -60.0), m, rng)
    weak = add_noise(np.full(1000, -200.0), m, rng)
    assert np.allclose(strong, -60.0, atol=1e-3)
    assert np.nanmean(10 ** (weak / 10)) == pytest.approx(10 ** (m.noise_dbm / 10), rel=0.1)


# one worker for this module under make test's --dist loadgroup: otherwise each worker that ran one of its tests
# built the module-scoped demo flight again
pytestmark = pytest.mark.xdist_group("simulator-sensor")


@pytest.fixture(scope="module")
def demo() -> SimResult:
    return simulate("demo", seed=3)


def test_scans_are_1hz_quantised_and_in_range(demo: SimResult) -> None:
    s = demo.scans
    assert np.all(np.diff(s.t_ns) == 1_000_000_000)
    assert s.rssi_dbm.shape == (s.t_ns.size, 8)
    v = s.rssi_dbm[np.isfinite(s.rssi_dbm)]
    assert v.size > 0 and v.min() >= -120.0 and v.max() <= -10.0
    assert np.all(np.mod(v * 2, 1) == 0)
    used = {t["channel"] for t in demo.truth["transmitters"]} | {demo.truth["beacon"]["channel"]}
    assert used == {0, 7}
    for ch in range(8):
        assert np.isfinite(s.rssi_dbm[:, ch]).any() == (ch in used)
    assert 8 * 60 <= demo.truth["duration_s"] <= 10.5 * 60  # demo is an 8-10 minute flight


def test_scan_positions_are_gps_positions_near_the_truth(demo: SimResult) -> None:
    tr, s = demo.trajectory, demo.scans
    steps = np.round((s.t_ns - demo.truth["t0_ns"]) / 1e8).astype(int)
    from rssiloc.services.runtime.geo.frame import LocalFrame
    home = demo.truth["home"]
    lat, lon = LocalFrame(home["lat"], home["lon"]).to_geodetic(tr.x[steps], tr.y[steps])
    err = geodesic_distance_m(s.lat, s.lon, lat, lon)
    assert 0.3 < float(np.sqrt(np.mean(err**2))) < 4.0  # a wandering offset of about 1.5 m, never zero
    assert np.allclose(s.alt_m - s.rel_alt_m, home["alt_m"])


def test_truth_is_complete_and_beacon_matches_the_targets(demo: SimResult, tmp_path: Path) -> None:
    t = json.loads(json.dumps(demo.truth))
    for key in ("scenario", "seed", "vehicle_sysid", "t0_ns", "home", "transmitters", "beacon", "loiter", "sensor",
                "flight_plan", "n_scans"):
        assert key in t
    assert t["vehicle_sysid"] == 1 and t["beacon"]["channel"] == 7 and t["n_scans"] == demo.scans.t_ns.size
    for tx in t["transmitters"]:
        assert abs(tx["p0_dbm"] - t["beacon"]["p0_dbm"]) < 1.0 and tx["d0_m"] == 100.0
    lo = t["loiter"]
    assert t["t0_ns"] < lo["t_start_ns"] < lo["t_end_ns"]
    # during the first loiter the aircraft is on the circle around the loiter point
    m = (demo.scans.t_ns > lo["t_start_ns"] + 10e9) & (demo.scans.t_ns < lo["t_end_ns"])
    r = geodesic_distance_m(demo.scans.lat[m], demo.scans.lon[m], lo["lat"], lo["lon"])
    assert abs(float(np.median(r)) - lo["radius_m"]) < 10.0
    assert t["sensor"]["floor_dbm"] == -120 and t["sensor"]["step_db"] == 0.5


def test_rssi_follows_the_path_loss_of_the_truth(demo: SimResult) -> None:
    """Fitting the truth's log-distance model to the scans gives n and P0 near the truth (the max-of-window
    sensor biases P0 upward by a few dB; that is the paper's sensor, not an error)."""
    tx = demo.truth["transmitters"][0]
    s = demo.scans
    d = np.hypot(geodesic_distance_m(s.lat, s.lon, tx["lat"], tx["lon"]), s.rel_alt_m - tx["height_m"])
    ok = np.isfinite(s.rssi_dbm[:, 0]) & (s.rel_alt_m > 50)
    u = 10 * np.log10(d[ok] / tx["d0_m"])
    (p0, n), *_ = np.linalg.lstsq(np.column_stack([np.ones(ok.sum()), -u]), s.rssi_dbm[ok, 0], rcond=None)
    assert n == pytest.approx(tx["n"], abs=0.35)
    assert 0.0 < p0 - tx["p0_dbm"] < 8.0


def test_simulate_is_deterministic_and_seeded() -> None:
    a = simulate("demo", seed=5, duration_s=120.0)
    b = simulate("demo", seed=5, duration_s=120.0)
    c = simulate("demo", seed=6, duration_s=120.0)
    assert np.array_equal(a.scans.rssi_dbm, b.scans.rssi_dbm, equal_nan=True) and a.truth == b.truth
    assert a.truth["transmitters"][0]["lat"] != c.truth["transmitters"][0]["lat"]
    assert a.scans.t_ns.size == 120 and a.truth["duration_s"] == pytest.approx(120.0)


def test_start_time_override() -> None:
    r = simulate("demo", seed=0, duration_s=5.0, t0_ns=1_000_000_000_000_000_000)
    assert r.truth["t0_ns"] == 1_000_000_000_000_000_000 and r.scans.t_ns[0] == r.truth["t0_ns"] + 1_000_000_000


def test_csv_contract(demo: SimResult, tmp_path: Path) -> None:
    path = tmp_path / "demo.csv"
    rows = demo.write_csv(path)
    lines = path.read_text().splitlines()
    # the offline contract's columns first (extended, never renamed), then the attitude at the scan
    assert lines[0] == "time_s,lat,lon,alt_m,channel,rssi_dbm,roll_deg,pitch_deg,yaw_deg" and len(lines) == rows + 1
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert rows == int(np.isfinite(demo.scans.rssi_dbm).sum())
    assert set(np.unique(data[:, 4]).astype(int)) == {0, 7}
    first = demo.scans
    assert data[0, 0] == pytest.approx(first.t_ns[0] / 1e9)
    assert data[0, 3] == pytest.approx(first.rel_alt_m[0], abs=0.01)
    assert np.all(np.diff(data[:, 0]) >= 0)
    att = np.degrees(demo.attitude_at_scans())
    assert np.all(np.abs(data[:, 6]) <= 180.0) and np.all(np.abs(data[:, 7]) <= 90.0)
    assert data[0, 6:9] == pytest.approx(att[0], abs=0.01)


@pytest.mark.parametrize("name", ["gtu-sim", "gtu-flight", "konya"])
def test_named_scenarios_match_their_sites(name: str) -> None:
    r = simulate(name, seed=0, duration_s=200.0)
    t = r.truth
    area_km2 = (2 * t["survey_area"]["half_side_m"]) ** 2 / 1e6
    assert area_km2 == pytest.approx({"gtu-sim": math.pi, "gtu-flight": 0.95, "konya": 70.51}[name], rel=1e-6)
    chans = [tx["channel"] for tx in t["transmitters"]]
    assert len(chans) >= 1 and len(set(chans)) == len(chans) and 7 not in chans
    assert np.isfinite(r.scans.rssi_dbm[:, 7]).any()

"""The pure engine: iterations, calibration precedence, late calibration, first-loiter calibration, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from rssiloc.schemas.messages import Calibration, Estimate, RssiSample
from rssiloc.services.estimator.engine import Beacon, EngineConfig, Estimator, FixedCalibration
from rssiloc.services.estimator.pathloss import distance_to_rssi
from rssiloc.services.runtime.geo.frame import LocalFrame, geodesic_distance_m
from tests.support.synthetic import T0_NS, circle_xy, flight, lawnmower_xy

TX = (40.806, 29.359)


def run(engine: Estimator, samples: list[RssiSample]) -> list[Estimate]:
    out = []
    for s in samples:
        out.extend(engine.on_sample(s).estimates)
    return out


def test_iteration_every_n_samples_with_fixed_calibration() -> None:
    f = flight(*TX, n=500)
    ests = run(Estimator(EngineConfig(methods=("svd", "paper"), fixed=FixedCalibration(-40, 100, 2.0))),
               f.samples())
    svd = [e for e in ests if e.method == "svd"]
    # iteration 1 flies one straight leg: collinear samples cannot say which side the transmitter is on
    assert [e.n_samples for e in svd] == list(range(100, 501, 50))
    assert [e.iteration for e in svd] == list(range(2, 11))
    assert all(e.t_ns == int(f.t_ns[e.n_samples - 1]) for e in ests)  # source time of the newest sample used
    assert svd[-1].calibration_source == "manual" and svd[-1].p0_dbm == -40 and svd[-1].n == 2.0
    assert float(geodesic_distance_m(svd[-1].lat, svd[-1].lon, *TX)) < 5.0


def test_late_calibration_gives_the_same_estimates_as_an_early_one() -> None:
    f = flight(*TX, n=600, sigma_db=3.0, seed=2)
    cal = Calibration(T0_NS, "1", 0, -40.0, 100.0, 2.0, 3.0, 0, "manual")
    early = Estimator(EngineConfig(methods=("svd", "paper")))
    early.on_calibration(cal)
    e_early = run(early, f.samples())
    late = Estimator(EngineConfig(methods=("svd", "paper")))
    samples = f.samples()
    assert run(late, samples[:420]) == []  # waits, drops nothing
    caught_up = late.on_calibration(cal).estimates
    e_late = caught_up + run(late, samples[420:])
    strip = lambda es: [(e.method, e.n_samples, e.lat, e.lon, e.iteration, e.iteration_error, e.n_nodes)  # noqa: E731
                        for e in es if e.n_samples >= 400]
    assert strip(e_late) == strip(e_early)
    assert {e.n_samples for e in caught_up} == {400}


def test_bus_calibration_outranks_flags_and_repeats_are_no_ops() -> None:
    f = flight(*TX, n=100)
    eng = Estimator(EngineConfig(fixed=FixedCalibration(-50, 100, 3.0)))
    run(eng, f.samples())
    bus_cal = Calibration(T0_NS, "1", 0, -40.0, 100.0, 2.0, 0.0, 0, "manual")
    first = eng.on_calibration(bus_cal).estimates
    assert len(first) == 1 and first[0].p0_dbm == -40.0 and first[0].n_samples == 100
    assert eng.on_calibration(bus_cal).estimates == []  # an echo changes nothing


def test_channel_filter_and_beacon_not_estimated() -> None:
    f = flight(*TX, n=100)
    eng = Estimator(EngineConfig(channels=frozenset({1}), fixed=FixedCalibration(-40, 100, 2.0)))
    assert run(eng, f.samples(channel=0)) == [] and eng.ignored == 100
    assert len(run(eng, f.samples(channel=1))) == 2


def beacon_flight(beacon_lat: float, beacon_lon: float) -> tuple[list[RssiSample], list[RssiSample]]:
    """Loiter (r=250 m, 2 turns) 400 m east of the beacon, then a lawnmower over the target; 1 Hz."""
    frame = LocalFrame(beacon_lat, beacon_lon)
    lx, ly = circle_xy(160, 250.0, turns=2.0, cx=400.0)
    sx, sy = lawnmower_xy(900, 1500.0)
    sx, sy = sx + 1200.0, sy + 900.0  # the target at (1300, 800) m from the beacon
    x, y = np.concatenate((lx, sx)), np.concatenate((ly, sy))
    lat, lon = frame.to_geodetic(x, y)
    h = 120.0
    d_beacon = np.sqrt(x**2 + y**2 + h**2)
    d_target = np.sqrt((x - 1300) ** 2 + (y - 800) ** 2 + h**2)
    rb = distance_to_rssi(d_beacon, -41.0, 100.0, 2.3)
    rt = distance_to_rssi(d_target, -41.0, 100.0, 2.3)
    t = T0_NS + np.arange(x.size, dtype=np.int64) * 10**9
    mk = lambda ch, r: [RssiSample(int(t[i]), "v1", ch, float(lat[i]), float(lon[i]), 200.0, h, float(r[i]))  # noqa: E731
                        for i in range(x.size)]
    return mk(7, rb), mk(0, rt)


def test_first_loiter_calibration_from_beacon() -> None:
    blat, blon = 40.80, 29.35
    beacon, target = beacon_flight(blat, blon)
    eng = Estimator(EngineConfig(methods=("svd",), beacon=Beacon(7, blat, blon)))
    cals, ests = [], []
    for b, s in zip(beacon, target, strict=True):
        for out in (eng.on_sample(s), eng.on_sample(b)):
            cals.extend(out.calibrations)
            ests.extend(out.estimates)
    assert cals and {c.channel for c in cals} == {0}  # published for the target channel, never the beacon's
    c = cals[0]
    assert c.source == "first-loiter" and c.d0_m == 100.0 and c.n_samples > 50
    assert c.p0_dbm == pytest.approx(-41.0, abs=0.5) and c.n == pytest.approx(2.3, abs=0.05) and not c.n_from_prior
    assert c.t_ns < beacon[300].t_ns  # detected at the loiter, not at the end
    assert all(e.channel == 0 and e.calibration_source == "first-loiter" for e in ests)
    tlat, tlon = LocalFrame(blat, blon).to_geodetic([1300.0], [800.0])
    assert float(geodesic_distance_m(ests[-1].lat, ests[-1].lon, tlat[0], tlon[0])) < 5.0


def test_identical_replays_are_identical() -> None:
    f = flight(*TX, n=400, sigma_db=4.0, seed=9)
    cfg = EngineConfig(methods=("svd", "paper", "paper-rms"), fixed=FixedCalibration(-40, 100, 2.0))
    a = [(e.lat, e.lon, e.iteration_error) for e in run(Estimator(cfg), f.samples())]
    b = [(e.lat, e.lon, e.iteration_error) for e in run(Estimator(cfg), f.samples())]
    assert a == b and len(a) >= 20


@pytest.mark.parametrize("lat,lon", [(69.65, 18.96), (-16.5, 179.9995), (-16.5, -179.9995)])
def test_engine_high_latitude_and_antimeridian(lat: float, lon: float) -> None:
    f = flight(lat, lon, n=400)
    if abs(lon) > 179:
        assert f.lon.min() < -179.9 and f.lon.max() > 179.9  # the survey straddles the antimeridian
    ests = run(Estimator(EngineConfig(fixed=FixedCalibration(-40, 100, 2.0))), f.samples())
    e = ests[-1]
    assert -180.0 <= e.lon <= 180.0
    assert float(geodesic_distance_m(e.lat, e.lon, lat, lon)) < 5.0

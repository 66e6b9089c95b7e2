"""The estimator's engine: no input kills it (poles, times at the schema's edge, hostile values), per-id state
is bounded, and a straight-line flight is reported as ambiguous instead of one confident (possibly mirrored) point."""

from __future__ import annotations

import tracemalloc
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from rssiloc.schemas.messages import T_NS_MAX, Calibration, Estimate, RssiSample
from rssiloc.services.estimator.__main__ import handle
from rssiloc.services.estimator.engine import Beacon, EngineConfig, Estimator, FixedCalibration, Outputs, Rejected
from rssiloc.services.estimator.pathloss import distance_to_rssi
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.geo.frame import LocalFrame, geodesic_distance_m
from tests.support.synthetic import flight

TX = (40.806, 29.359)
CAL = FixedCalibration(-40.0, 100.0, 2.0)


def estimates(engine: Estimator, samples: list[RssiSample]) -> list[Estimate]:
    out: list[Estimate] = []
    for s in samples:
        out.extend(engine.on_sample(s).estimates)
    return out


def final_ml(samples: list[RssiSample], **cfg: Any) -> Estimate:
    eng = Estimator(EngineConfig(methods=("ml",), every=len(samples), **cfg))
    (est,) = estimates(eng, samples)
    return est


# -- no input kills it ------------------------------------------------------------------------------------------
def test_a_track_over_the_north_pole_starting_at_the_pole_gives_a_sensible_estimate() -> None:
    """The issue: one sample at lat 90 killed every estimator (`frame centre out of range`). The first sample here
    is the pole itself, so the track's frame is centred on it, and the survey crosses it."""
    tx = (89.996, 45.0)  # 445 m from the pole
    f = flight(*tx, n=400, sigma_db=1.0, seed=3)
    frame = LocalFrame(*tx)
    px, py = frame.to_local([90.0], [0.0])
    rssi = float(distance_to_rssi(np.hypot(np.hypot(px[0], py[0]), 100.0), -40.0, 100.0, 2.0))
    pole = RssiSample(int(f.t_ns[0]) - 1_000_000_000, "1", 0, 90.0, 0.0, 200.0, 100.0, rssi)
    est = final_ml([pole, *f.samples()], fixed=CAL)
    err = float(geodesic_distance_m(est.lat, est.lon, *tx))
    assert err < 30.0, (est, err)
    assert est.radius95_m is not None and err < est.radius95_m


def test_times_at_the_schemas_edge_work_and_beyond_it_are_rejected_not_raised() -> None:
    f = flight(*TX, n=200)
    n = len(f.t_ns)
    late = [RssiSample(T_NS_MAX - (n - i) * 1_000_000_000, s.vehicle, s.channel, s.lat, s.lon, s.alt_m, s.rel_alt_m,
                       s.rssi_dbm) for i, s in enumerate(f.samples())]
    eng = Estimator(EngineConfig(methods=("ml", "svd"), every=n, fixed=CAL))
    for bad_t in (2**63, 2**64 + 5, -1):
        with pytest.raises(Rejected) as info:
            eng.on_sample(RssiSample(bad_t, "1", 0, *TX, 100.0, 100.0, -60.0))
        assert info.value.reason == "bad_time"
    with pytest.raises(Rejected) as info:
        eng.on_sample(RssiSample(late[0].t_ns, "1", 0, float("nan"), TX[1], 100.0, 100.0, -60.0))
    assert info.value.reason == "bad_position"
    ests = estimates(eng, late)  # the rejections left no trace: the 200 good samples give both estimates
    assert sorted(e.method for e in ests) == ["ml", "svd"]
    assert all(e.t_ns == T_NS_MAX - 1_000_000_000 and e.n_samples == n for e in ests)
    assert all(float(geodesic_distance_m(e.lat, e.lon, *TX)) < 5.0 for e in ests)


def test_one_wild_fix_cannot_spoil_a_track_even_as_its_first_sample() -> None:
    f = flight(*TX, n=300, sigma_db=1.0, seed=5)
    good = f.samples()
    wild = RssiSample(int(f.t_ns[0]), "1", 0, 90.0, 0.0, 100.0, 100.0, -60.0)
    eng = Estimator(EngineConfig(methods=("ml",), every=50))
    rejected = 0
    ests: list[Estimate] = []
    for s in [wild, *good[:150], wild, *good[150:]]:  # first, and once among good ones
        try:
            ests.extend(eng.on_sample(s).estimates)
        except Rejected as exc:
            assert exc.reason == "far_from_track"
            rejected += 1
    assert rejected == 9 + 1 and eng.restarted == 1  # 9 good samples wait; the 10th starts the track on them
    assert eng.channels[("1", 0)].track.n == 300  # ... and none of them is lost
    assert ests[-1].n_samples == 300 and float(geodesic_distance_m(ests[-1].lat, ests[-1].lon, *TX)) < 15.0


class _FakeBus:
    """What `handle` needs of a Bus: counters and publish (optionally failing)."""

    def __init__(self, fail_publish: bool = False) -> None:
        self.counters = Counters(__import__("logging").getLogger("test"))
        self.fail_publish = fail_publish
        self.published: list[Any] = []

    def publish(self, key: str, msg: Any, cache: int | None = None) -> None:
        if self.fail_publish:
            raise RuntimeError("session closed")
        self.published.append((key, msg))


def test_the_service_loop_turns_any_engine_or_publish_exception_into_a_counted_rejection() -> None:
    sample = RssiSample(1, "1", 0, *TX, 100.0, 100.0, -60.0)
    cal = Calibration(1, "1", 0, -40.0, 100.0, 2.0, 0.0, 0, "manual")

    def boom(_msg: object) -> Outputs:
        raise OverflowError("Python int too large to convert to C long")

    broken: Any = SimpleNamespace(on_sample=boom, on_calibration=boom)
    bus: Any = _FakeBus()
    handle(bus, broken, sample)
    handle(bus, broken, cal)
    assert bus.counters["rejected_engine_error"] == 2
    handle(bus, Estimator(EngineConfig()), RssiSample(2**63, "1", 0, *TX, 100.0, 100.0, -60.0))
    assert bus.counters["rejected_bad_time"] == 1
    # publishing fails (a closed session, an estimate outside its schema): that output is lost, not the service
    eng = Estimator(EngineConfig(methods=("ml",), every=100))
    failing: Any = _FakeBus(fail_publish=True)
    for s in flight(*TX, n=100).samples():
        handle(failing, eng, s)
    assert failing.counters["rejected_publish_error"] == 1 and failing.counters["samples"] == 100


# -- identity: bounded per-id state ---------------------------------------------------------------------------------
def test_3000_vehicle_ids_keep_the_state_at_the_cap_and_memory_flat() -> None:
    """The issue: 3,000 distinct ids grew the estimator by 243 MB, never freed. Beacon tracks are bounded too."""
    cap = 256
    eng = Estimator(EngineConfig(methods=("ml",), max_tracks=cap, beacon=Beacon(7, *TX)))
    f = flight(*TX, n=3)
    tracemalloc.start()
    try:
        base = tracemalloc.take_snapshot()
        for i in range(3000):
            for s in f.samples(vehicle=f"v{i}"):
                eng.on_sample(s)
            eng.on_sample(RssiSample(int(f.t_ns[0]), f"v{i}", 7, *TX, 100.0, 100.0, -50.0))
        grown = sum(st.size_diff for st in tracemalloc.take_snapshot().compare_to(base, "filename"))
    finally:
        tracemalloc.stop()
    assert len(eng.channels) == cap and len(eng.beacons) == cap
    assert eng.evicted == 2 * (3000 - cap)
    assert grown < 20e6, f"{grown / 1e6:.1f} MB"  # 256 + 256 small tracks; unbounded it was 243 MB


def test_the_least_recently_fed_track_is_the_one_evicted() -> None:
    eng = Estimator(EngineConfig(methods=("ml",), max_tracks=2))
    s = flight(*TX, n=1).samples
    for v in ("a", "b"):
        eng.on_sample(s(vehicle=v)[0])
    eng.on_sample(s(vehicle="a")[0])  # a is fed again: b is now the oldest
    eng.on_sample(s(vehicle="c")[0])
    assert list(eng.channels) == [("a", 0), ("c", 0)] and eng.evicted == 1
    assert eng.channels[("a", 0)].track.n == 2  # the survivor kept its samples


# -- ambiguity ------------------------------------------------------------------------------------------------------
LINE_LAT = float(LocalFrame(*TX).to_geodetic([0.0], [-400.0])[0][0])  # the line of line_flight(400)


def line_flight(north_m: float, sigma_db: float = 2.0, seed: int = 1) -> Any:
    """600 samples on one straight east-west leg 3 km long, the transmitter `north_m` north of it."""
    x = np.linspace(-1500.0, 1500.0, 600)
    return flight(*TX, n=600, sigma_db=sigma_db, seed=seed, xy=(x, np.zeros_like(x)), offset_m=(200.0, -north_m))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_straight_line_flight_is_ambiguous_and_its_region_holds_the_truth(seed: int) -> None:
    """The issue: ml reported the mirror point 1,094 m off with a 95% radius of 313 m. Now the estimate says it
    cannot tell the sides apart, names the mirror, and its 95% circle and ellipse hold the truth either way."""
    f = line_flight(400.0, seed=seed)
    est = final_ml(f.samples(), fixed=CAL)  # calibrated: the range to the line is known, only its side is not
    err = float(geodesic_distance_m(est.lat, est.lon, f.tx_lat, f.tx_lon))
    assert est.radius95_m is not None and err < est.radius95_m
    if seed == 2:  # this noise draws a fit near the line (the elevation term takes the peak): one wide region
        assert not est.ambiguous and est.radius95_m > 2 * abs(est.lat - LINE_LAT) * 111_000
    else:
        assert est.ambiguous and est.mirror_lat is not None and est.mirror_lon is not None
        mirror_err = float(geodesic_distance_m(est.mirror_lat, est.mirror_lon, f.tx_lat, f.tx_lon))
        assert min(err, mirror_err) < 100.0  # one of the two candidates is the transmitter
        sides = float(geodesic_distance_m(est.lat, est.lon, est.mirror_lat, est.mirror_lon))
        assert 600.0 < sides < 1000.0  # the two are the transmitter and its reflection, ~2 x 400 m apart
    frame = LocalFrame(est.lat, est.lon)
    tx_e, tx_n = frame.to_local([f.tx_lat], [f.tx_lon])
    assert est.cov_ee_m2 is not None and est.cov_en_m2 is not None and est.cov_nn_m2 is not None
    cov = np.array([[est.cov_ee_m2, est.cov_en_m2], [est.cov_en_m2, est.cov_nn_m2]])
    d = np.array([tx_e[0], tx_n[0]])
    assert d @ np.linalg.solve(cov, d) <= 5.991  # inside the 95% ellipse


def test_a_transmitter_on_the_line_or_a_good_survey_is_not_ambiguous() -> None:
    on_line = final_ml(line_flight(0.0).samples(), fixed=CAL)
    assert not on_line.ambiguous and on_line.mirror_lat is None
    survey = final_ml(flight(*TX, n=600, sigma_db=2.0, seed=4).samples())
    assert not survey.ambiguous and survey.mirror_lat is None and survey.mirror_lon is None
    assert float(geodesic_distance_m(survey.lat, survey.lon, *TX)) < 30.0

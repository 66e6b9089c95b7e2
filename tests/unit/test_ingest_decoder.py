"""Decoder: RSSI_SCAN / GLOBAL_POSITION_INT / SYSTEM_TIME -> samples and positions, every rejection counted."""

from __future__ import annotations

import pytest

from rssiloc.schemas.messages import RssiSample, VehiclePosition
from rssiloc.services.ingest.decoder import Decoder
from rssiloc.services.runtime.mavlink.positions import Fix, PositionTrack, interpolate
from tests.support.decoder_messages import NO, NOPOS, T0_US, gpi, make, samples, scan, systime


def test_scan_with_position_exact_values() -> None:
    d, counters = make()
    outs = d.on_rssi_scan(7, scan(T0_US, 473_977_123, -85_455_321, [-6543, NO, -1, NO, NO, NO, NO, -13000],
                                  alt=512_345, rel=-1_234))
    assert [k for k, _ in outs] == ["rssiloc/v7/rssi/0", "rssiloc/v7/rssi/2", "rssiloc/v7/rssi/7"]
    s0 = outs[0][1]
    assert s0 == RssiSample(T0_US * 1000, "v7", 0, 47.3977123, -8.5455321, 512.345, -1.234, -65.43)
    assert [s.rssi_dbm for s in samples(outs)] == [-65.43, -0.01, -130.0]
    assert counters["samples"] == 3 and counters.rejected_total() == 0


def test_fixed_vehicle_id_and_other_systems_rejected() -> None:
    d, counters = make(vehicle="uav1")
    assert samples(d.on_rssi_scan(3, scan(T0_US)))[0].vehicle == "uav1"
    assert d.on_rssi_scan(4, scan(T0_US + 1)) == []
    assert counters["rejected_other_system"] == 1
    with pytest.raises(ValueError):
        make(vehicle="alive")


@pytest.mark.parametrize(("raw", "reason"), [(1, "rssi_range"), (-13001, "rssi_range"), (float("nan"), "nan")])
def test_bad_rssi_rejected_per_channel(raw: float, reason: str) -> None:
    d, counters = make()
    outs = d.on_rssi_scan(1, scan(T0_US, rssi=[raw, -5000, NO, NO, NO, NO, NO, NO]))
    assert [s.channel for s in samples(outs)] == [1]
    assert counters[f"rejected_{reason}"] == 1


@pytest.mark.parametrize(("lat", "lon", "reason"), [
    (0, 0, "null_island"), (2928, -1102, "null_island"), (910_000_000, 0, "lat_lon_range"),
    (10, 1_810_000_000, "lat_lon_range"),
])
def test_bad_scan_position_rejected(lat: int, lon: int, reason: str) -> None:
    d, counters = make()
    assert d.on_rssi_scan(1, scan(T0_US, lat, lon)) == []
    assert counters[f"rejected_{reason}"] == 1


def test_altitude_out_of_schema_range_rejected() -> None:
    d, counters = make()
    assert d.on_rssi_scan(1, scan(T0_US, alt=25_000_000)) == []
    assert counters["rejected_alt_range"] == 1


def test_time_backwards_and_duplicates() -> None:
    d, counters = make()
    assert d.on_rssi_scan(1, scan(T0_US + 2000))
    assert d.on_rssi_scan(1, scan(T0_US + 2000)) == []
    assert d.on_rssi_scan(1, scan(T0_US + 1000)) == []
    assert d.on_rssi_scan(1, scan(T0_US + 3000))
    assert d.on_rssi_scan(1, scan(T0_US + 2000)) == []  # a late duplicate is a duplicate, not time going back
    assert counters["rejected_duplicate"] == 2 and counters["rejected_time_backwards"] == 1
    assert d.on_rssi_scan(1, scan(0)) == [] and counters["rejected_bad_time"] == 1


def test_position_jump_rejected_then_reanchored_by_consistent_points() -> None:
    d, counters = make()
    assert d.on_rssi_scan(1, scan(T0_US))
    # 0.01 deg of latitude (1.1 km) in 1 s: 1100 m/s
    assert d.on_rssi_scan(1, scan(T0_US + 1_000_000, lat=473_977_000 + 100_000)) == []
    assert counters["rejected_position_jump"] == 1
    assert d.on_rssi_scan(1, scan(T0_US + 2_000_000, lat=473_977_000 + 200))  # 2 m from the reference: fine
    # three consistent points far away: the vehicle really is there
    far = [d.on_rssi_scan(1, scan(T0_US + (3 + k) * 1_000_000, lat=483_977_000 + k * 100)) for k in range(3)]
    assert [bool(o) for o in far] == [False, False, True]


def test_position_before_first_system_time_is_held_then_published() -> None:
    d, counters = make(position_rate_hz=0)
    assert d.on_global_position(1, gpi(100_000)) == []
    assert d.on_system_time(1, systime(100_100, unix_us=0)) == []  # time not set yet
    assert counters["system_time_unset"] == 1
    outs = d.on_system_time(1, systime(100_200))
    (pos,) = [m for _, m in outs]
    assert pos == VehiclePosition(T0_US * 1000, "v1", 47.3977, 8.5455, 500.0, 100.0, 1.23, -0.45, 0.06, 90.0)
    later = d.on_global_position(1, gpi(100_250, hdg=65535))[0][1]
    assert isinstance(later, VehiclePosition) and later.heading_deg is None


def test_fixes_without_any_system_time_rejected_at_the_end() -> None:
    d, counters = make()
    d.on_global_position(1, gpi(1000))
    d.finish()
    assert counters["rejected_no_time_sync"] == 1


def test_pre_fix_null_island_positions_dropped() -> None:
    d, counters = make()
    d.on_system_time(1, systime(99_000))
    assert d.on_global_position(1, gpi(99_500, lat=0, lon=0)) == []
    assert counters["rejected_null_island"] == 1


def test_position_rate_limited_in_source_time() -> None:
    d, counters = make(position_rate_hz=2.0)
    d.on_system_time(1, systime(100_000))
    published = [bool(d.on_global_position(1, gpi(100_000 + k * 100, lat=473_977_000 + k))) for k in range(11)]
    assert published == [True, False, False, False, False, True, False, False, False, False, True]
    assert counters["positions"] == 3 and counters["positions_decimated"] == 8


def interp_setup() -> Decoder:
    d, _ = make()
    d.on_system_time(1, systime(99_000))
    d.on_global_position(1, gpi(100_000, lat=473_977_000, lon=85_455_000, alt=500_000, rel=100_000))
    d.on_global_position(1, gpi(101_000, lat=473_978_000, lon=85_457_000, alt=510_000, rel=110_000))
    return d


def test_scan_without_position_interpolated_between_fixes() -> None:
    d = interp_setup()
    outs = d.on_rssi_scan(1, scan(T0_US + 250_000, NOPOS, NOPOS))
    s = samples(outs)[0]
    assert s.t_ns == (T0_US + 250_000) * 1000
    assert s.lat == pytest.approx(47.3977 + 0.25 * 0.0001, abs=1e-12)
    assert s.lon == pytest.approx(8.5455 + 0.25 * 0.0002, abs=1e-12)
    assert s.alt_m == pytest.approx(502.5) and s.rel_alt_m == pytest.approx(102.5)


def test_scan_after_newest_fix_waits_for_the_next_fix() -> None:
    d = interp_setup()
    assert d.on_rssi_scan(1, scan(T0_US + 1_500_000, NOPOS, NOPOS)) == []
    outs = d.on_global_position(1, gpi(102_000, lat=473_979_000))
    s = samples(outs)[0]
    assert s.lat == pytest.approx(47.39785, abs=1e-12)
    assert isinstance(outs[-1][1], VehiclePosition)


def test_interpolation_gap_over_2s_rejected() -> None:
    d, counters = make()
    d.on_system_time(1, systime(99_000))
    d.on_global_position(1, gpi(100_000))
    d.on_global_position(1, gpi(102_500, lat=473_977_100))
    assert d.on_rssi_scan(1, scan(T0_US + 1_000_000, NOPOS, NOPOS)) == []
    assert counters["rejected_interp_gap"] == 1
    assert d.on_rssi_scan(1, scan(T0_US + 5_000_000, NOPOS, NOPOS)) == []  # 2.5 s after the newest fix
    assert counters["rejected_interp_gap"] == 2


def test_pending_scan_without_fix_rejected_at_end() -> None:
    d, counters = make()
    d.on_rssi_scan(1, scan(T0_US, NOPOS, NOPOS))
    d.finish()
    assert counters["rejected_no_position"] == 1


def test_interpolate_across_the_antimeridian() -> None:
    a = Fix(0, 10.0, 179.9999, 0.0, 0.0)
    b = Fix(1_000, 10.0, -179.9999, 0.0, 0.0)
    mid = interpolate(a, b, 500)
    assert abs(abs(mid.lon) - 180.0) < 1e-9
    assert interpolate(a, b, 750).lon == pytest.approx(-179.99995, abs=1e-9)


def test_track_exact_fix_and_too_old() -> None:
    track = PositionTrack()
    track.add(Fix(1_000_000_000, 1.0, 2.0, 3.0, 4.0))
    track.add(Fix(2_000_000_000, 1.5, 2.0, 3.0, 4.0))
    assert track.at(2_000_000_000) == Fix(2_000_000_000, 1.5, 2.0, 3.0, 4.0)
    assert track.at(500_000_000).value == "no_position"  # type: ignore[union-attr]
    with pytest.raises(ValueError):
        track.add(Fix(2_000_000_000, 0, 0, 0, 0))

"""Pairing an RSSI log kept on another clock with a flight log (services/offline/join.py, rssi_logs.py): the clock
offset recovered from the readings on a real ArduCopter SITL track (seeded synthetic readings: log-distance, 4 dB
log-normal noise, 1 Hz stamped to the second like rtl_power), placement and attitude interpolation by their closed
forms, and the RSSI logs' readers (rtl_power's lines, a headed CSV) on good and bad input."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rssiloc.services.estimator.ml import FitOptions, Readings, ml_estimate, weak_prior
from rssiloc.services.offline.join import MAX_GAP_S, attitude_at, fit_offset, join
from rssiloc.services.offline.rssi_logs import RssiLog, load_rssi_log, parse_timezone
from rssiloc.services.offline.tracks import Track, load_track
from rssiloc.services.runtime.geo.frame import LocalFrame
from rssiloc.services.sensor.bands import parse_band

BIN = Path(__file__).resolve().parents[1] / "data" / "sitl_copter_lawnmower.bin"
TRUE_OFFSET_S = 37.4  # track time - device time
TX_LOCAL_M = (120.0, -60.0)


def synthetic_log(track: Track, seed: int) -> tuple[RssiLog, LocalFrame]:
    """Readings at 1 Hz of device time, stamped to the whole second (rtl_power's resolution)."""
    frame = LocalFrame.centred_on(track.lat, track.lon)
    t_dev = np.arange(track.t_s[0] - TRUE_OFFSET_S + 5.0, track.t_s[-1] - TRUE_OFFSET_S - 5.0, 1.0)
    t_tr = t_dev + TRUE_OFFSET_S
    x, y = frame.to_local(np.interp(t_tr, track.t_s, track.lat), np.interp(t_tr, track.t_s, track.lon))
    d = np.sqrt((x - TX_LOCAL_M[0]) ** 2 + (y - TX_LOCAL_M[1]) ** 2 + np.interp(t_tr, track.t_s, track.rel_alt_m) ** 2)
    r = -40.0 - 25.0 * np.log10(d) + np.random.default_rng(seed).normal(0.0, 4.0, d.size)
    return RssiLog(np.floor(t_dev), np.zeros(d.size, dtype=np.int64), r, Counter(), "synthetic"), frame


def error_m(track: Track, log: RssiLog, frame: LocalFrame, offset_s: float) -> float:
    j = join(track, log, offset_s)
    x, y = frame.to_local(j.lat, j.lon)
    sol = ml_estimate(Readings(x, y, j.rel_alt_m, j.rssi_db), weak_prior(), FitOptions(estimate_lag=False))
    return float(np.hypot(sol.x - TX_LOCAL_M[0], sol.y - TX_LOCAL_M[1]))


@pytest.mark.parametrize("seed", [0, 1])
def test_the_clock_offset_is_recovered_and_moves_the_estimate_back(seed: int) -> None:
    track = load_track(BIN)
    log, frame = synthetic_log(track, seed)
    fit = fit_offset(track, log, 300.0)
    # stamps floored to the second: the best offset is the true one plus half a second on average
    assert abs(fit.offset_s - (TRUE_OFFSET_S + 0.5)) <= 3.0, fit.offset_s
    assert fit.cost < fit.zero_cost
    assert error_m(track, log, frame, fit.offset_s) < 0.5 * error_m(track, log, frame, 0.0)


def straight_track() -> Track:
    t = np.array([0.0, 1.0, 2.0, 10.0, 11.0])
    lat = np.array([10.0, 10.001, 10.002, 10.003, 10.004])
    att_t = np.array([0.0, 0.2, 0.4])
    att = np.array([[0.0, 0.0, 350.0], [10.0, -2.0, 359.0], [20.0, -4.0, 9.0]])
    return Track(t, lat, np.full(5, 20.0), np.full(5, 100.0), np.array([0.0, 10, 20, 30, 40]), att_t, att, "test")


def test_placement_interpolates_between_close_positions_and_counts_the_rest() -> None:
    tr = straight_track()
    log = RssiLog(np.array([-1.0, 0.0, 0.5, 2.0, 5.0, 10.5, 12.0]), np.zeros(7, dtype=np.int64), np.arange(7.0),
                  Counter({"bad_line": 2}), "test")
    j = join(tr, log, 0.0)
    # before the track, inside a gap wider than MAX_GAP_S (2 -> 10 s), after it: no position
    assert MAX_GAP_S < 10.0 - 2.0
    assert j.rejected == Counter({"bad_line": 2, "no_position": 3})
    np.testing.assert_allclose(j.t_s, [0.0, 0.5, 2.0, 10.5])
    np.testing.assert_allclose(j.lat, [10.0, 10.0005, 10.002, 10.0035])
    np.testing.assert_allclose(j.rel_alt_m, [0.0, 5.0, 20.0, 35.0])
    assert list(join(tr, log, 1.0).t_s) == [0.0, 1.0, 1.5]  # the offset moves readings along the track


def test_attitude_interpolates_yaw_the_short_way_and_not_across_gaps() -> None:
    tr = straight_track()
    a = attitude_at(tr, np.array([0.1, 0.3, 0.4, 0.45]))
    np.testing.assert_allclose(a[0], [5.0, -1.0, 354.5])
    np.testing.assert_allclose(a[1], [15.0, -3.0, 4.0])  # 359 -> 9 through 0, not back through 180
    np.testing.assert_allclose(a[2], [20.0, -4.0, 9.0])
    assert np.isnan(a[3]).all()  # after the last frame


def rtl_line(stamp: str, values: list[float], low: int = 433_900_000, high: int = 433_940_000) -> str:
    return f"{stamp}, {low}, {high}, 10000.00, 4096, " + ", ".join(f"{v:.2f}" for v in values) + "\n"


def test_rtl_power_lines_give_band_powers_on_the_stated_zone(tmp_path: Path) -> None:
    f = tmp_path / "scan.csv"
    f.write_text(rtl_line("2026-12-24, 03:00:00", [-50.0] * 4) + "garbage\n" +
                 rtl_line("2026-12-24, 03:00:01", [-40.0] * 4))
    band = parse_band("0=433.92M:20k")  # two of the four 10 kHz bins
    log = load_rssi_log(f, [band], parse_timezone("+03:00"))
    assert log.kind == "rtl_power CSV" and log.rejected == Counter({"bad_line": 1})
    np.testing.assert_allclose(log.rssi_db, [-50.0 + 10 * np.log10(2), -40.0 + 10 * np.log10(2)])
    # 03:00 at UTC+3 is midnight UTC
    np.testing.assert_allclose(log.t_s - log.t_s[0], [0.0, 1.0])
    assert log.t_s[0] == pytest.approx(1798070400.0)
    with pytest.raises(ValueError, match="--channel"):
        load_rssi_log(f, [], parse_timezone("UTC"))


def test_a_headed_csv_with_unix_or_iso_times(tmp_path: Path) -> None:
    f = tmp_path / "rssi.csv"
    f.write_text("time_utc,channel,rssi_dbm\n2026-12-24T00:00:01Z,1,-70.5\n2026-12-24T00:00:00,0,-71\nx,0,1\n"
                 "2026-12-24T00:00:02Z,999,-1\n")
    log = load_rssi_log(f, [])
    assert list(log.channel) == [0, 1] and list(log.rssi_db) == [-71.0, -70.5]  # time order
    assert log.rejected == Counter({"bad_row": 2})
    g = tmp_path / "other.csv"
    g.write_text("when,power\n1,2\n")
    with pytest.raises(ValueError, match="time_s"):
        load_rssi_log(g, [])
    with pytest.raises(ValueError, match="time zone"):
        parse_timezone("Mars/Olympus")


@given(st.lists(st.text(max_size=60), max_size=8))
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_any_lines_give_a_log_or_a_value_error(tmp_path: Path, lines: list[str]) -> None:
    f = tmp_path / "fuzz.csv"
    f.write_text("\n".join(lines), encoding="utf-8", errors="replace")
    try:
        log = load_rssi_log(f, [parse_band("0=433.92M:20k")])
    except ValueError:
        return
    assert log.t_s.size == log.rssi_db.size == log.channel.size and np.all(np.diff(log.t_s) >= 0)

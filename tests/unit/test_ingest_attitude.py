"""ATTITUDE -> the attitude on each RssiSample: interpolation, hold, gaps, yaw wrap, bad frames counted and the
scan kept."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from rssiloc.services.runtime.mavlink.attitude_track import Attitude, AttitudeTrack
from tests.support.decoder_messages import NOPOS, T0_US, gpi, make, samples, scan, systime


def att(boot_ms: int, roll: float = 0.3, pitch: float = -0.05, yaw: float = 1.0) -> SimpleNamespace:
    return SimpleNamespace(time_boot_ms=boot_ms, roll=roll, pitch=pitch, yaw=yaw)


def test_track_interpolates_holds_and_wraps_yaw() -> None:
    tr = AttitudeTrack()
    tr.add(Attitude(0, 0.0, 0.0, math.radians(170.0)))
    tr.add(Attitude(100_000_000, 0.2, 0.1, math.radians(-170.0)))  # 20 deg later across +-180
    mid = tr.at(50_000_000)
    assert mid is not None and mid.roll == pytest.approx(0.1) and mid.pitch == pytest.approx(0.05)
    assert abs(math.degrees(mid.yaw)) == pytest.approx(180.0, abs=1e-6)  # not 0: the short way round
    held = tr.at(100_000_000 + 200_000_000)
    assert held is not None and held.roll == 0.2  # within HOLD_S after the newest
    assert tr.at(100_000_000 + 300_000_000) is None and tr.at(-1) is None
    assert not tr.add(Attitude(100_000_000, 9.0, 9.0, 9.0))  # not newer: ignored
    tr.add(Attitude(900_000_000, 0.0, 0.0, 0.0))  # 0.8 s gap: nothing in between is known
    assert tr.at(500_000_000) is None


def test_samples_carry_the_attitude_at_their_time() -> None:
    d, counters = make()
    d.on_system_time(1, systime(100_000))
    d.on_global_position(1, gpi(99_900))  # the system becomes vehicle v1
    d.on_attitude(1, att(100_000, roll=0.2, yaw=-1.0))
    d.on_attitude(1, att(100_100, roll=0.4, yaw=-1.2))
    s = samples(d.on_rssi_scan(1, scan(T0_US + 50_000)))  # halfway between the two, 50 ms after boot 100 s
    assert s and all(x.roll_deg == round(math.degrees(0.3), 1) for x in s)
    assert s[0].yaw_deg == round(math.degrees(-1.1), 1) and s[0].pitch_deg == round(math.degrees(-0.05), 1)
    assert counters["attitudes"] == 2 and counters.rejected_total() == 0


def test_position_less_scan_gets_attitude_when_its_fix_comes() -> None:
    d, _c = make()
    d.on_system_time(1, systime(100_000))
    d.on_global_position(1, gpi(100_000))
    d.on_attitude(1, att(100_000, roll=0.0))
    assert d.on_rssi_scan(1, scan(T0_US + 150_000, NOPOS, NOPOS)) == []  # waits for a fix after it
    d.on_attitude(1, att(100_200, roll=0.2))
    s = samples(d.on_global_position(1, gpi(100_200)))
    assert s and s[0].roll_deg == round(math.degrees(0.15), 1)


@pytest.mark.parametrize("bad", [dict(roll=float("nan")), dict(pitch=2.0), dict(yaw=float("inf")), dict(roll=4.0)])
def test_bad_attitude_rejected_and_the_scan_kept(bad: dict[str, float]) -> None:
    d, counters = make()
    d.on_system_time(1, systime(100_000))
    d.on_global_position(1, gpi(99_900))
    d.on_attitude(1, att(100_000, **bad))
    s = samples(d.on_rssi_scan(1, scan(T0_US)))
    assert len(s) == 2 and s[0].roll_deg is None and s[0].yaw_deg is None  # no attitude, the readings kept
    assert counters["rejected_bad_attitude"] == 1


def test_attitude_before_the_clock_or_vehicle_is_dropped_quietly() -> None:
    d, counters = make()
    d.on_attitude(1, att(100_000))  # no vehicle yet
    d.on_global_position(1, gpi(99_900))  # held: no clock
    d.on_attitude(1, att(100_000))
    assert counters["attitudes_unsynced"] == 1 and counters.rejected_total() == 0
    d.on_system_time(1, systime(100_000))
    s = samples(d.on_rssi_scan(1, scan(T0_US)))
    assert s and s[0].roll_deg is None  # no attitude ever accepted: the sample says unknown

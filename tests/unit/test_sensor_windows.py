"""Windows (the paper's max of each 1 s window, and mean/median/p90), the source clock, and positions at a time."""

from __future__ import annotations

import math

import pytest

from rssiloc.services.runtime.mavlink.clock import SourceClock
from rssiloc.services.runtime.mavlink.fix_track import Fix, FixTrack, Miss
from rssiloc.services.sensor.windows import Windower

S = 10**9
T0 = 1_714_554_000 * S  # 2024-05-01T09:00:00Z


def feed(w: Windower, readings: list[tuple[float, int, float]]) -> list[tuple[float, tuple[float | None, ...]]]:
    out = []
    for t, ch, v in readings:
        out += [(s.t_ns / S - T0 / S, s.values) for s in w.add(T0 + round(t * S), ch, v)]
    out += [(s.t_ns / S - T0 / S, s.values) for s in w.flush()]
    return out


def test_max_of_each_window_one_scan_per_window() -> None:
    reads = [(0.0, 0, -80.0), (0.1, 0, -70.0), (0.2, 1, -90.0), (0.4, 0, -75.0),  # window [-0.5, 0.5)
             (0.6, 0, -60.0), (1.2, 1, -95.0), (1.3, 1, -85.0)]  # [0.5, 1.5)
    got = feed(Windower(1.0, "max"), reads)
    assert [v for _t, v in got] == [(-70.0, -90.0, *[None] * 6), (-60.0, -85.0, *[None] * 6)]
    assert got[0][0] == pytest.approx(0.175) and got[1][0] == pytest.approx((0.6 + 1.2 + 1.3) / 3)


@pytest.mark.parametrize(("reduce", "want"), [
    ("max", -60.0), ("median", -70.0), ("p90", -62.0),
    ("mean", 10 * math.log10((10**-8 + 10**-7 + 10**-6) / 3)),
])
def test_reducers(reduce: str, want: float) -> None:
    (_t, values), = feed(Windower(1.0, reduce), [(0.0, 3, -80.0), (0.1, 3, -70.0), (0.2, 3, -60.0)])
    assert values[3] == pytest.approx(want)


def test_one_report_per_window_with_jitter_never_merges() -> None:
    """A 1 Hz microcontroller, its reports +-0.3 s late or early: the grid is centred on the first, so each
    report stays alone in its window."""
    jitter = [0.0, 0.3, -0.3, 0.25, -0.2, 0.0, 0.3]
    got = feed(Windower(1.0), [(k + j, 0, -70.0 - k) for k, j in enumerate(jitter)])
    assert [v[0] for _t, v in got] == [-70.0 - k for k in range(len(jitter))]


def test_late_readings_grace_and_clock_jumps() -> None:
    w = Windower(1.0, grace_s=0.2)
    assert w.add(T0, 0, -70.0) == []
    assert w.tick(T0 + round(0.69 * S)) == []  # the window ends at 0.5 s; 0.2 s of grace
    (scan,) = w.tick(T0 + round(0.71 * S))
    assert scan.values[0] == -70.0
    assert w.add(T0 + round(0.4 * S), 0, -50.0) == []  # its window has closed: late
    assert w.late == 1
    w.add(T0 + 1 * S, 0, -71.0)
    (scan,) = w.add(T0 + 3600 * S, 0, -72.0)  # an hour ahead: a new grid, the open window emitted
    assert scan.values[0] == -71.0 and w.jumps == 1
    (scan,) = w.add(T0 + 10 * S, 0, -73.0)  # and back: a jump too, never "late" forever
    assert scan.values[0] == -72.0 and w.jumps == 2


def test_clock_follows_system_time_rate_and_least_delay() -> None:
    c = SourceClock()
    assert c.now(5 * S, T0) == T0 and c.state == 0  # the host's clock until SYSTEM_TIME
    assert not c.on_system_time(0, 0, 1000)  # no GPS time yet: ignored
    # the simulator at 20x: SYSTEM_TIME every 50 ms of host time, one of them 10 ms late on the way
    for k in range(8):
        late = 10_000_000 if k == 5 else 0
        assert c.on_system_time(k * 50_000_000 + late, (T0 + k * S) // 1000, 60_000 + 1000 * k)
    assert c.state == 2
    assert c.now(7 * 50_000_000 + 25_000_000, 0) == pytest.approx(T0 + 7.5 * S, abs=0.05 * S)
    assert c.boot_to_unix_ns(60_000 + 3500) == T0 + round(3.5 * S)
    # a restarted flight an hour earlier: a jump, the rate measured afresh
    c.on_system_time(10 * S, (T0 - 3600 * S) // 1000, 1000)
    assert c.jumps == 1 and c.state == 1 and c.now(10 * S + S // 2, 0) == T0 - 3600 * S + S // 2


def test_positions_interpolate_wait_and_gap() -> None:
    track = FixTrack()
    assert track.at(T0) is Miss.PENDING
    track.add(Fix(T0, 40.0, 179.9999, 100.0, 10.0))
    track.add(Fix(T0 + S, 40.001, -179.9999, 110.0, 20.0))
    mid = track.at(T0 + S // 2)
    assert isinstance(mid, Fix)
    assert (mid.lat, mid.alt_m, abs(mid.lon)) == pytest.approx((40.0005, 105.0, 180.0))  # across the antimeridian
    assert track.at(T0 + 2 * S) is Miss.PENDING and track.at(T0 - 1) is Miss.NONE
    track.add(Fix(T0 + 5 * S, 40.002, -179.9, 100.0, 10.0))
    assert track.at(T0 + 3 * S) is Miss.NONE  # 4 s between fixes: no position


def test_attitude_on_the_wire_in_degrees_yaw_the_short_way_none_in_a_gap() -> None:
    """The companion's attitudes (runtime/mavlink/attitude_track.py, ingest's own rule) as the sensor's RssiSample
    carries them: degrees to 0.1, yaw interpolated the short way across +-180, none across a gap."""
    from rssiloc.services.runtime.mavlink.attitude_track import Attitude, AttitudeTrack, wire_degrees

    track = AttitudeTrack()
    assert track.at(T0) is None
    assert track.add(Attitude(T0, math.radians(10), math.radians(2), math.radians(179)))
    assert track.add(Attitude(T0 + S // 10, math.radians(20), math.radians(4), math.radians(-179)))
    assert not track.add(Attitude(T0 + S // 10, 0.0, 0.0, 0.0))  # not newer
    mid = track.at(T0 + S // 20)
    assert mid is not None
    roll, pitch, yaw = wire_degrees(mid)
    assert (roll, pitch, abs(yaw)) == (15.0, 3.0, 180.0)
    assert track.add(Attitude(T0 + S, 0.0, 0.0, 0.0))
    assert track.at(T0 + S // 2) is None  # 0.9 s between frames: no attitude
    newest = track.at(T0 + S)
    assert newest is not None and wire_degrees(newest) == (0.0, 0.0, 0.0)

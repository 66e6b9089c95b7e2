"""Ingest: the time rule (wild times rejected, real jumps adopted), poles, bounded per-system state,
per-vehicle counters, and no message that raises."""

from __future__ import annotations

import logging
from types import SimpleNamespace

import pytest

from rssiloc.schemas.messages import T_NS_MAX, RssiSample
from rssiloc.services.ingest.clock import BootClock, Update
from rssiloc.services.ingest.decoder import MAX_SYSTEMS, Decoder
from rssiloc.services.ingest.validate import TIME_CONFIRM, TimeGuard
from rssiloc.services.runtime.bus.counters import Counters

NO = 32767
NOPOS = 2147483647
UINT64_MAX = 2**64 - 1
T0_US = 1_700_000_000_000_000
BOOT_OFFSET_US = T0_US - 100_000 * 1000  # boot time 100 s is T0
WEEK_US = 7 * 86400 * 10**6


def make(**kw: object) -> tuple[Decoder, Counters]:
    counters = Counters(logging.getLogger("test"))
    return Decoder(counters, **kw), counters  # type: ignore[arg-type]


def scan(t_us: int, lat: int = 473_977_000, lon: int = 85_455_000) -> SimpleNamespace:
    return SimpleNamespace(time_usec=t_us, lat=lat, lon=lon, alt=500_000, relative_alt=100_000,
                           rssi=[-6543, NO, NO, NO, NO, NO, NO, NO])


def gpi(boot_ms: int, lat: int = 473_977_000, lon: int = 85_455_000) -> SimpleNamespace:
    return SimpleNamespace(time_boot_ms=boot_ms, lat=lat, lon=lon, alt=500_000, relative_alt=100_000,
                           vx=0, vy=0, vz=0, hdg=0)


def systime(boot_ms: int, unix_us: int | None = None) -> SimpleNamespace:
    return SimpleNamespace(time_boot_ms=boot_ms,
                           time_unix_usec=BOOT_OFFSET_US + boot_ms * 1000 if unix_us is None else unix_us)


def n_samples(outs: list) -> int:
    return sum(isinstance(m, RssiSample) for _, m in outs)


@pytest.mark.timeout(10)
@pytest.mark.parametrize("wild_us", [T0_US + 3600 * 10**6, T0_US + 50 * 365 * 86400 * 10**6, UINT64_MAX,
                                     2**63 // 1000 + 1, 1_000_000_000_000_000])
def test_one_wild_scan_then_100_valid_all_pass(wild_us: int) -> None:
    d, counters = make()
    assert n_samples(d.on_rssi_scan(1, scan(T0_US))) == 1
    assert d.on_rssi_scan(1, scan(wild_us)) == []
    got = [n_samples(d.on_rssi_scan(1, scan(T0_US + (i + 1) * 1_000_000))) for i in range(100)]
    assert got == [1] * 100
    assert counters["rejected_bad_time"] + counters["rejected_time_ahead"] == 1
    assert counters["rejected_time_backwards"] == 0 and counters["time_jumps"] == 0


@pytest.mark.timeout(10)
def test_a_wild_first_scan_is_replaced_by_the_valid_stream_after_k() -> None:
    d, counters = make()
    assert n_samples(d.on_rssi_scan(1, scan(T0_US + WEEK_US)))  # nothing to compare the first one with
    got = [n_samples(d.on_rssi_scan(1, scan(T0_US + i * 1_000_000))) for i in range(20)]
    assert got == [0] * (TIME_CONFIRM - 1) + [1] * (20 - TIME_CONFIRM + 1)
    assert counters["time_jumps"] == 1


@pytest.mark.timeout(10)
@pytest.mark.parametrize("step_us", [WEEK_US, -3600 * 10**6, -WEEK_US])
def test_a_real_jump_is_adopted_after_k_consistent_scans(step_us: int) -> None:
    d, counters = make()
    for i in range(10):
        assert n_samples(d.on_rssi_scan(1, scan(T0_US + i * 1_000_000)))
    # a GPS week change (+1 week) or a rewound log: every following scan agrees with the new time
    got = [n_samples(d.on_rssi_scan(1, scan(T0_US + step_us + (10 + i) * 1_000_000))) for i in range(30)]
    assert got == [0] * (TIME_CONFIRM - 1) + [1] * (30 - TIME_CONFIRM + 1)
    assert counters["time_jumps"] == 1
    assert d.vehicle_counters("v1")["time_jumps"] == 1


@pytest.mark.timeout(10)
def test_a_small_step_back_is_not_a_new_timeline() -> None:
    g = TimeGuard()
    t = T0_US * 1000
    for i in range(5):
        assert g.check(t + i * 10**9) is None
        g.accept(t + i * 10**9)
    # a log that repeats from 8 s back: time_backwards, then the repeats of accepted times are duplicates
    assert [g.check(t + i * 10**9 - 8 * 10**9) for i in range(10)] == ["time_backwards"] * 8 + ["duplicate"] * 2
    assert g.check(t + 5 * 10**9) is None and g.jumps == 0


@pytest.mark.timeout(10)
def test_wild_candidates_that_disagree_are_never_adopted() -> None:
    g = TimeGuard()
    t = T0_US * 1000
    g.accept(t)
    wild = [t + 10**15, t + 3 * 10**15, t + 2 * 10**15, t - 10**15, t + 10**17, t + 10**17]
    assert [g.check(w) for w in wild] == ["time_ahead"] * 3 + ["time_backwards"] + ["time_ahead"] * 2
    assert g.check(T_NS_MAX + 1) == "bad_time" and g.check(0) == "bad_time" and g.jumps == 0


def test_one_wild_system_time_does_not_move_the_clock() -> None:
    c = BootClock()
    assert c.update(BOOT_OFFSET_US + 1000, 1) is Update.OK
    before = c.to_unix_ns(5000)
    assert before is not None
    assert c.update(BOOT_OFFSET_US + WEEK_US, 2000) is Update.HELD
    assert c.update(UINT64_MAX, 2000) is Update.BAD
    assert c.update(BOOT_OFFSET_US + 3_000_000, 3000) is Update.OK
    assert c.to_unix_ns(5000) == before
    for k in range(3):  # three SYSTEM_TIMEs a week later that agree: the time source really changed
        got = c.update(BOOT_OFFSET_US + WEEK_US + (4 + k) * 1_000_000, (4 + k) * 1000)
    assert got is Update.JUMPED and c.to_unix_ns(5000) == before + WEEK_US * 1000


@pytest.mark.timeout(10)
def test_one_wild_system_time_drops_no_position_less_scan() -> None:
    d, counters = make()
    d.on_system_time(1, systime(100_000))
    placed = 0
    for i in range(80):  # 20 s: fixes at 4 Hz, position-less scans at 1 Hz, one wild SYSTEM_TIME
        boot = 100_000 + i * 250
        if i == 20:
            assert d.on_system_time(1, systime(boot, unix_us=T0_US + 3 * WEEK_US)) == []
        if i % 4 == 1:
            placed += n_samples(d.on_rssi_scan(1, scan(T0_US + (boot - 100_000) * 1000 - 100_000, NOPOS, NOPOS)))
        placed += n_samples(d.on_global_position(1, gpi(boot, lat=473_977_000 + i * 10)))
    placed += n_samples(d.finish())
    assert placed == 20
    assert counters["rejected_system_time_jump"] == 1 and counters.rejected_total() == 1


@pytest.mark.timeout(10)
def test_a_confirmed_fix_time_jump_starts_a_new_track() -> None:
    d, counters = make()
    d.on_system_time(1, systime(100_000))
    for i in range(8):
        d.on_global_position(1, gpi(100_000 + i * 250))
    for k in range(3):  # the autopilot's time source moved back an hour, confirmed by three SYSTEM_TIMEs
        d.on_system_time(1, systime(102_000 + k * 1000, unix_us=BOOT_OFFSET_US - 3600 * 10**6
                                    + (102_000 + k * 1000) * 1000))
    assert counters["clock_jumps"] == 1
    outs = []
    for i in range(8, 20):
        outs += d.on_global_position(1, gpi(100_000 + i * 250))
    assert counters["time_jumps"] == 1 and len(outs) > 0  # no ValueError from a track going back in time
    assert counters["rejected_internal_error"] == 0


@pytest.mark.parametrize(("lat", "ok"), [(900_000_000, False), (-900_000_000, False), (899_000_001, False),
                                         (899_000_000, True), (-899_000_000, True)])
def test_polar_scans_and_fixes(lat: int, ok: bool) -> None:
    d, counters = make()
    assert bool(d.on_rssi_scan(1, scan(T0_US, lat=lat))) is ok
    d.on_system_time(2, systime(100_000))
    assert bool(d.on_global_position(2, gpi(100_000, lat=lat))) is ok
    assert counters["rejected_polar"] == (0 if ok else 2)


class Broken:
    """A message the dispatch accepts, whose fields break the decoder."""

    def __init__(self, kind: str, **fields: object) -> None:
        self.kind = kind
        self.__dict__.update(fields)

    def get_type(self) -> str:
        return self.kind

    def get_srcSystem(self) -> int:
        return 1


@pytest.mark.timeout(10)
def test_no_message_raises_from_on_message() -> None:
    d, counters = make()
    bad = [Broken("RSSI_SCAN", time_usec=T0_US, lat=1, lon=2, alt=0, relative_alt=0, rssi=None),
           Broken("RSSI_SCAN", time_usec="x"), Broken("GLOBAL_POSITION_INT"), Broken("SYSTEM_TIME", time_unix_usec=[]),
           Broken("ATTITUDE", roll=None, pitch=0, yaw=0), Broken("RSSI_SCAN", time_usec=float("nan"))]
    for m in bad:
        assert d.on_message(m) == []
    assert counters["rejected_internal_error"] == len(bad)
    ok = Broken("RSSI_SCAN", **vars(scan(T0_US)))
    assert n_samples(d.on_message(ok)) == 1  # the decoder goes on


@pytest.mark.timeout(20)
def test_3000_system_ids_stay_bounded_and_counters_are_per_vehicle() -> None:
    d, counters = make()
    for sysid in range(3000):
        d.on_rssi_scan(sysid, scan(T0_US + sysid))
        d.on_system_time(sysid + 10_000, systime(100_000))  # clocks of systems that are no vehicle
    assert len(d.vehicle_ids) == MAX_SYSTEMS and len(d._clocks) == MAX_SYSTEMS
    assert counters["evicted_systems"] == 3000 - MAX_SYSTEMS == d.shared["evicted_systems"]
    assert d.vehicle_ids[-1] == "v2999"
    d2, _ = make()
    d2.on_rssi_scan(1, scan(T0_US))
    d2.on_rssi_scan(1, scan(T0_US))  # duplicate
    d2.on_rssi_scan(2, scan(T0_US, lat=0, lon=0))  # null island
    assert d2.vehicle_counters("v1") == {"scans": 2, "samples": 1, "rejected_duplicate": 1}
    assert d2.vehicle_counters("v2") == {"scans": 1, "rejected_null_island": 1}
    d3, _ = make(vehicle="uav1")
    for sysid in range(1, 300):
        d3.on_rssi_scan(sysid, scan(T0_US + sysid))
    assert d3.vehicle_ids == ["uav1"] and d3.shared["rejected_other_system"] == 298

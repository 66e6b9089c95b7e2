"""The simulator's MAVLink, decoded by a receiver built from schemas/mavlink/rssiloc.xml with stock pymavlink
(mavgen into a temporary directory: neither the project's ingest nor its generated dialect module)."""

from __future__ import annotations

import io
import itertools
import struct
import threading
from collections import Counter, defaultdict
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from rssiloc.services.simulator.api import SimResult, simulate
from rssiloc.services.simulator.mavlink_out import INT16_MAX, INT32_MAX, Encoders, send
from tests.stock_mavlink import build_stock_dialect

REPO = Path(__file__).resolve().parents[2]


# one worker for this module under make test's --dist loadgroup: otherwise each worker that ran one of its tests
# built the module-scoped stock dialect (mavgen) and flight again
pytestmark = pytest.mark.xdist_group("simulator-mavlink")


@pytest.fixture(scope="module")
def stock(tmp_path_factory: pytest.TempPathFactory) -> ModuleType:
    return build_stock_dialect(tmp_path_factory.mktemp("stock_dialect"))


@pytest.fixture(scope="module")
def flight() -> SimResult:
    return simulate("demo", seed=2, duration_s=90.0)


def _tlog(result: SimResult, onboard: bool = False) -> bytes:
    buf = io.BytesIO()
    stats = send(result, None, buf, Encoders(), threading.Event(), speed=None, onboard_sensor=onboard)
    assert stats.frames > 0 and not stats.stopped
    return buf.getvalue()


def _decode(stock: ModuleType, tlog: bytes) -> list[tuple[int, Any]]:
    """Split the tlog (8-byte BE µs + frame) and decode every frame; any bad frame fails the test. Any: the
    messages are classes of a dialect generated at test time."""
    mav = stock.MAVLink(None)
    mav.robust_parsing = False
    out: list[tuple[int, Any]] = []
    pos = 0
    while pos < len(tlog):
        (t_us,) = struct.unpack(">Q", tlog[pos:pos + 8])
        assert tlog[pos + 8] == 0xFD, "every frame is MAVLink 2"
        length = tlog[pos + 9] + 12  # header 10 + payload + crc 2 (unsigned)
        frame = tlog[pos + 8: pos + 8 + length]
        msgs = mav.parse_buffer(frame)
        assert msgs is not None and len(msgs) == 1, f"frame at byte {pos} did not decode"
        assert msgs[0].get_type() != "BAD_DATA"
        out.append((t_us, msgs[0]))
        pos += 8 + length
    return out


def test_stock_receiver_decodes_every_message(stock: ModuleType, flight: SimResult) -> None:
    msgs = _decode(stock, _tlog(flight))
    counts = Counter((m.get_srcComponent(), m.get_type()) for _, m in msgs)
    seconds = 90
    assert counts[(1, "HEARTBEAT")] == pytest.approx(seconds, abs=1)
    assert counts[(1, "SYSTEM_TIME")] == pytest.approx(seconds, abs=1)
    assert counts[(1, "SYS_STATUS")] == pytest.approx(seconds, abs=1)
    assert counts[(1, "GLOBAL_POSITION_INT")] == pytest.approx(5 * seconds, abs=1)
    assert counts[(1, "ATTITUDE")] >= 5 * seconds
    assert counts[(191, "RSSI_SCAN")] == flight.scans.t_ns.size
    assert counts[(191, "HEARTBEAT")] == pytest.approx(seconds, abs=1)
    assert all(m.get_srcSystem() == 1 for _, m in msgs)
    times = [t for t, _ in msgs]
    assert times == sorted(times)
    # MAVLink sequence numbers count per sending component
    seqs: dict[int, list[int]] = defaultdict(list)
    for _, m in msgs:
        seqs[m.get_srcComponent()].append(m.get_seq())
    for s in seqs.values():
        assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(s))


def test_heartbeat_is_an_armed_arduplane(stock: ModuleType, flight: SimResult) -> None:
    hbs = [m for _, m in _decode(stock, _tlog(flight))
           if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1]
    assert {h.type for h in hbs} == {stock.MAV_TYPE_FIXED_WING}
    assert {h.autopilot for h in hbs} == {stock.MAV_AUTOPILOT_ARDUPILOTMEGA}
    assert all(h.base_mode & stock.MAV_MODE_FLAG_SAFETY_ARMED for h in hbs)
    # the first 90 s: TAKEOFF, then LOITER (the first loiter, where calibration happens)
    assert [h.custom_mode for h in hbs][:3] == [13, 13, 13] and hbs[-1].custom_mode == 12


def test_rssi_scan_carries_the_scans(stock: ModuleType, flight: SimResult) -> None:
    msgs = _decode(stock, _tlog(flight))
    scans = [(t, m) for t, m in msgs if m.get_type() == "RSSI_SCAN"]
    s = flight.scans
    assert [m.time_usec for _, m in scans] == (s.t_ns // 1000).tolist()
    assert [t for t, _ in scans] == (s.t_ns // 1000).tolist()
    rssi = np.array([m.rssi for _, m in scans], dtype=float)
    expect = np.where(np.isfinite(s.rssi_dbm), np.round(np.nan_to_num(s.rssi_dbm) * 100), INT16_MAX)
    assert np.array_equal(rssi, expect)
    lat = np.array([m.lat for _, m in scans]) / 1e7
    assert np.allclose(lat, s.lat, atol=1e-7)
    rel = np.array([m.relative_alt for _, m in scans]) / 1e3
    assert np.allclose(rel, s.rel_alt_m, atol=1e-3)


def test_global_position_int_and_attitude_values(stock: ModuleType, flight: SimResult) -> None:
    msgs = _decode(stock, _tlog(flight))
    gpi = [m for _, m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    fx = flight.fixes
    assert np.allclose([g.lon / 1e7 for g in gpi], fx.lon, atol=1e-7)
    assert np.allclose([g.vx / 100 for g in gpi], fx.vn, atol=0.01)
    boot = [g.time_boot_ms for g in gpi]
    assert np.all(np.diff(boot) == 200)
    att = [m for _, m in msgs if m.get_type() == "ATTITUDE"]
    roll = np.array([a.roll for a in att])
    assert np.allclose(roll, flight.attitude.roll, atol=1e-6)
    assert np.abs(roll).max() > 0.2  # the first loiter banks
    times = [m for _, m in msgs if m.get_type() == "SYSTEM_TIME"]
    assert times[0].time_unix_usec == flight.truth["t0_ns"] // 1000


def test_onboard_sensor_variant_sends_no_position(stock: ModuleType, flight: SimResult) -> None:
    scans = [m for _, m in _decode(stock, _tlog(flight, onboard=True)) if m.get_type() == "RSSI_SCAN"]
    assert scans and all(m.lat == INT32_MAX and m.lon == INT32_MAX for m in scans)


def test_stop_event_ends_sending_early() -> None:
    result = simulate("demo", seed=0, duration_s=30.0)
    stop = threading.Event()
    stop.set()
    stats = send(result, None, None, Encoders(), stop, speed=1.0)
    assert stats.stopped and stats.frames <= 10

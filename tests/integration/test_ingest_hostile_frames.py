"""Ingest as a process over real UDP: hostile frames never stop it nor poison what follows, and with a
signing key a forged unsigned position or clock cannot move or drop signed scans."""

from __future__ import annotations

import socket
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rssiloc.schemas.messages import RssiSample, ServiceStatus
from rssiloc.schemas.validation import decode
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from tests.harness import LocalBus, free_port, wait_on
from tests.support.signed_flight import KEY, flight, off_track_m

MOD = mavlink_dialect.load()
NO = 32767
T0_US = 1_700_000_000_000_000


class Inbox:
    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.samples: list[RssiSample] = []
        self.status: dict[str, ServiceStatus] = {}

    def __call__(self, sample: Any) -> None:
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        with self.cond:
            if "/rssi/" in key:
                self.samples.append(decode(RssiSample, payload))
            elif key.endswith("/status/ingest"):
                st = decode(ServiceStatus, payload)
                self.status[st.vehicle] = st
            self.cond.notify_all()

    def wait(self, predicate: Any, timeout: float = 30.0) -> bool:
        return wait_on(self.cond, predicate, timeout)


def scan(m: Any, t_us: int, lat: int = 473_977_000, dbm_c: int = -5000) -> bytes:
    return bytes(m.rssi_scan_encode(t_us, lat, 85_455_000, 500_000, 100_000, [dbm_c, NO, NO, NO, NO, NO, NO, NO])
                 .pack(m))


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_hostile_frames_then_100_valid_scans_all_pass(bus: LocalBus) -> None:
    port = free_port(socket.SOCK_DGRAM)
    inbox = Inbox()
    sub = bus.session.declare_subscriber("rssiloc/**", inbox)
    proc = bus.start("ingest", "rssiloc.services.ingest", "--mavlink", f"udpin:127.0.0.1:{port}",
                     "--status-period-s", "0.2")
    bus.wait_alive("ingest", proc=proc)
    m = MOD.MAVLink(None, srcSystem=3, srcComponent=158)
    other = MOD.MAVLink(None, srcSystem=4, srcComponent=158)
    rng = np.random.default_rng(12)
    # the first scan is valid; then UINT64_MAX, 3 years ahead, 1970, the two poles, and a pole from system 4
    hostile = [scan(m, T0_US), scan(m, 2**64 - 1), scan(m, T0_US + 10**14), scan(m, 1000),
               scan(m, T0_US + 1, 900_000_000), scan(m, T0_US + 2, -900_000_000), scan(other, T0_US, 900_000_000)]
    hostile += [rng.bytes(int(rng.integers(1, 400))) for _ in range(300)]
    hostile += [b"\xfd" + rng.bytes(int(rng.integers(0, 300))) for _ in range(100)]  # start byte, random rest
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for d in hostile:
            tx.sendto(d, ("127.0.0.1", port))
        for i in range(100):
            tx.sendto(scan(m, T0_US + (i + 1) * 1_000_000, dbm_c=-6000 - i), ("127.0.0.1", port))
    assert inbox.wait(lambda: len(inbox.samples) == 101), proc.log()
    assert [round(s.rssi_dbm * 100) for s in inbox.samples[1:]] == [-6000 - i for i in range(100)]
    assert all(abs(s.lat) < 89.9 and s.t_ns <= (T0_US + 101 * 10**6) * 1000 for s in inbox.samples)

    def settled() -> bool:
        st = inbox.status.get("v3")
        return st is not None and st.counters.get("samples", 0) == 101
    assert inbox.wait(settled), inbox.status
    v3, v4 = inbox.status["v3"].counters, inbox.status["v4"].counters
    assert v3["rejected_bad_time"] == 2 and v3["rejected_time_ahead"] == 1 and v3["rejected_polar"] == 2
    assert v4 == {**{k: n for k, n in v3.items() if k.startswith("link_")}, "scans": 1, "rejected_polar": 1}
    assert v3["link_frames"] >= 107 and "frames" not in v3  # link counters are labelled, not copied as the vehicle's
    assert proc.running()
    assert proc.stop() == 0
    sub.undeclare()


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_signed_link_forged_unsigned_position_and_clock_are_rejected(bus: LocalBus, tmp_path: Path) -> None:
    key_file = tmp_path / "key"
    key_file.write_bytes(KEY)
    port = free_port(socket.SOCK_DGRAM)
    inbox = Inbox()
    sub = bus.session.declare_subscriber("rssiloc/**", inbox)
    proc = bus.start("ingest", "rssiloc.services.ingest", "--mavlink", f"udpin:127.0.0.1:{port}", "--signing-key",
                     str(key_file), "--status-period-s", "0.2")
    bus.wait_alive("ingest", proc=proc)
    frames, forged = flight()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for f in frames:
            tx.sendto(f, ("127.0.0.1", port))
    assert inbox.wait(lambda: len(inbox.samples) == 30), proc.log()
    assert max(off_track_m(s) for s in inbox.samples) < 1.0  # none placed toward the forged fixes 50 km away

    def counted() -> bool:
        st = inbox.status.get("v1")
        return st is not None and st.counters.get("link_rejected_unsigned", 0) == forged
    assert inbox.wait(counted), inbox.status
    assert proc.stop() == 0
    sub.undeclare()

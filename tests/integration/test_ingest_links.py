"""ingest as a process: a .tlog one-shot conversion, UDP silence, a TCP link that drops and comes back, signing."""

from __future__ import annotations

import hashlib
import socket
import threading
from pathlib import Path
from typing import Any

import pytest

from rssiloc.schemas.messages import RssiSample, ServiceStatus, VehiclePosition
from rssiloc.schemas.validation import decode
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from tests.harness import REPO, LocalBus, free_port, wait_on

MOD = mavlink_dialect.load()
NO = 32767
T0_US = 1_700_000_000_000_000


class Inbox:
    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.samples: list[RssiSample] = []
        self.positions: list[VehiclePosition] = []
        self.status: list[ServiceStatus] = []

    def __call__(self, sample: Any) -> None:
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        with self.cond:
            if "/rssi/" in key:
                self.samples.append(decode(RssiSample, payload))
            elif key.endswith("/position"):
                self.positions.append(decode(VehiclePosition, payload))
            elif key.endswith("/status/ingest"):
                self.status.append(decode(ServiceStatus, payload))
            self.cond.notify_all()

    def wait(self, predicate: Any, timeout: float = 20.0) -> bool:
        return wait_on(self.cond, predicate, timeout)


def scans(mav: Any, first: int, n: int) -> list[bytes]:
    return [bytes(mav.rssi_scan_encode(T0_US + i * 100_000, 473_977_000 + i * 100, 85_455_000, 500_000, 100_000,
                                       [-5000 - i, NO, NO, NO, NO, NO, NO, NO]).pack(mav))
            for i in range(first, first + n)]


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_tlog_is_a_one_shot_conversion(bus: LocalBus) -> None:
    inbox = Inbox()
    sub = bus.session.declare_subscriber("rssiloc/**", inbox)
    proc = bus.start("ingest", "rssiloc.services.ingest", "--mavlink", str(REPO / "tests/data/sunsun24_prefix.tlog"),
                     "--position-rate-hz", "0")
    assert proc.popen.wait(30) == 0, proc.log()
    assert inbox.wait(lambda: len(inbox.positions) == 29 and inbox.status)
    sub.undeclare()
    final = inbox.status[-1]
    assert final.vehicle == "v1" and final.counters["rejected_null_island"] == 22
    assert final.t_ns == inbox.positions[-1].t_ns
    assert "counters at exit" in proc.log()


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_udp_source_that_goes_silent_and_comes_back(bus: LocalBus) -> None:
    port = free_port(socket.SOCK_DGRAM)
    inbox = Inbox()
    bus.session.declare_subscriber("rssiloc/**", inbox)
    proc = bus.start("ingest", "rssiloc.services.ingest", "--mavlink", f"udpin:127.0.0.1:{port}",
                     "--status-period-s", "0.2")
    bus.wait_alive("ingest", proc=proc)
    mav = MOD.MAVLink(None, srcSystem=2, srcComponent=158)
    for frame in scans(mav, 0, 5):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            tx.sendto(frame, ("127.0.0.1", port))
    assert inbox.wait(lambda: len(inbox.samples) == 5)
    n_status = len(inbox.status)
    assert inbox.wait(lambda: len(inbox.status) >= n_status + 3)  # silence: the service lives on, reporting
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:  # the sender restarts on a new port
        for frame in scans(mav, 5, 5):
            tx.sendto(frame, ("127.0.0.1", port))
    assert inbox.wait(lambda: len(inbox.samples) == 10), proc.log()
    assert [s.vehicle for s in inbox.samples] == ["v2"] * 10
    assert proc.stop() == 0


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_tcp_link_that_drops_and_comes_back(bus: LocalBus) -> None:
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    server.settimeout(20)
    port = server.getsockname()[1]
    inbox = Inbox()
    bus.session.declare_subscriber("rssiloc/**", inbox)
    proc = bus.start("ingest", "rssiloc.services.ingest", "--mavlink", f"tcp:127.0.0.1:{port}", "--vehicle", "uav9")
    bus.wait_alive("ingest", proc=proc)
    mav = MOD.MAVLink(None, srcSystem=1, srcComponent=158)
    try:
        conn, _ = server.accept()
        stream = b"".join(scans(mav, 0, 6))
        conn.sendall(stream[:-10])  # the link drops in the middle of the last frame
        assert inbox.wait(lambda: len(inbox.samples) == 5)
        conn.close()
        conn, _ = server.accept()  # ingest reconnects by itself
        conn.sendall(b"".join(scans(mav, 6, 4)))
        assert inbox.wait(lambda: len(inbox.samples) == 9), proc.log()
        conn.close()
    finally:
        server.close()
    assert [round(s.rssi_dbm * 100) for s in inbox.samples] == [-5000 - i for i in (0, 1, 2, 3, 4, 6, 7, 8, 9)]
    assert proc.stop() == 0
    assert "link" in proc.log()


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_signing_key_rejects_unsigned_scans(bus: LocalBus, tmp_path: Path) -> None:
    key_file = tmp_path / "key"
    key_file.write_text("a passphrase\n")
    port = free_port(socket.SOCK_DGRAM)
    inbox = Inbox()
    bus.session.declare_subscriber("rssiloc/**", inbox)
    proc = bus.start("ingest", "rssiloc.services.ingest", "--mavlink", f"udpin:127.0.0.1:{port}",
                     "--signing-key", str(key_file), "--status-period-s", "0.2")
    bus.wait_alive("ingest", proc=proc)
    signed = MOD.MAVLink(None, srcSystem=1, srcComponent=158)
    signed.signing.secret_key = hashlib.sha256(b"a passphrase").digest()
    signed.signing.sign_outgoing = True
    signed.signing.timestamp = 1
    unsigned = MOD.MAVLink(None, srcSystem=1, srcComponent=158)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for i in range(6):
            tx.sendto(scans(signed if i % 2 == 0 else unsigned, i, 1)[0], ("127.0.0.1", port))
    assert inbox.wait(lambda: any(s.counters.get("link_rejected_unsigned", 0) == 3 for s in inbox.status)), \
        proc.log()
    assert inbox.wait(lambda: len(inbox.samples) == 3)
    assert [round(s.rssi_dbm * 100) for s in inbox.samples] == [-5000, -5002, -5004]
    assert proc.stop() == 0

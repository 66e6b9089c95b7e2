"""`python -m rssiloc.services.simulator` as a real process: liveliness on Zenoh, MAVLink over UDP, files, clean
stop."""

from __future__ import annotations

import json
import socket
import struct
import time
from pathlib import Path

import pytest

from tests.harness import LocalBus, free_port

RSSI_SCAN_ID = (51000).to_bytes(3, "little")


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_simulator_process_sends_mavlink_and_writes_files(bus: LocalBus, tmp_path: Path) -> None:
    port = free_port(socket.SOCK_DGRAM)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(0.5)
    truth, csv, tlog = tmp_path / "truth.json", tmp_path / "sim.csv", tmp_path / "sim.tlog"
    proc = bus.start("simulator", "rssiloc.services.simulator", "--scenario", "demo", "--seed", "4", "--duration", "40",
                     "--speed", "8", "--mavlink", f"udpout:127.0.0.1:{port}", "--truth", str(truth),
                     "--csv", str(csv), "--tlog", str(tlog))
    bus.wait_alive("simulator", 1, timeout=60, proc=proc)
    datagrams: list[bytes] = []
    deadline = time.monotonic() + 60
    while proc.popen.poll() is None and time.monotonic() < deadline:
        try:
            datagrams.append(sock.recv(65536))
        except TimeoutError:
            continue
    sock.close()
    assert proc.popen.wait(30) == 0, proc.log()
    scans = [d for d in datagrams if d[0] == 0xFD and d[7:10] == RSSI_SCAN_ID]
    assert len(scans) >= 30, f"{len(datagrams)} datagrams, {len(scans)} RSSI_SCAN"
    t = json.loads(truth.read_text())
    assert t["scenario"] == "demo" and t["seed"] == 4 and t["n_scans"] == 40
    assert csv.read_text().splitlines()[0] == "time_s,lat,lon,alt_m,channel,rssi_dbm,roll_deg,pitch_deg,yaw_deg"
    data = tlog.read_bytes()
    (first_us,) = struct.unpack(">Q", data[:8])
    assert first_us == t["t0_ns"] // 1000 and data[8] == 0xFD
    assert "40 scans" in proc.log()


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_simulator_stops_cleanly_on_sigterm(bus: LocalBus, tmp_path: Path) -> None:
    tlog = tmp_path / "sim.tlog"
    port = free_port(socket.SOCK_DGRAM)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(20)
    proc = bus.start("simulator", "rssiloc.services.simulator", "--scenario", "demo", "--speed", "1",
                     "--mavlink", f"udpout:127.0.0.1:{port}", "--tlog", str(tlog))
    bus.wait_alive("simulator", 1, timeout=60, proc=proc)
    first = sock.recv(65536)  # it is flying: a frame arrived
    sock.close()
    assert first[0] == 0xFD
    assert proc.stop() == 0, proc.log()
    data = tlog.read_bytes()
    pos = 0
    while pos < len(data):  # the file ends on a whole frame: closed cleanly
        assert data[pos + 8] == 0xFD
        pos += 8 + data[pos + 9] + 12
    assert pos == len(data) and pos > 0
    assert "(stopped)" in proc.log()

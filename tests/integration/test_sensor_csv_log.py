"""`rssiloc sensor --csv-log FILE`: the sensor's own log of its windows, as the field's setup needs it (an SDR
logging on its own clock, joined after the flight with the autopilot's log). rtl_power lines along a real
ArduCopter SITL DataFlash track, stamped on a receiver clock 12.3 s behind, go through a real sensor process; its
CSV holds exactly the windows it sent as RSSI_SCAN, `rssiloc join` finds the clock offset from it and `rssiloc
estimate` locates the transmitter; a second run never overwrites the log."""

from __future__ import annotations

import csv
import json
import socket
import subprocess
import sys
import threading
from datetime import UTC, datetime
from pathlib import Path

import pytest

from rssiloc.services.offline.rssi_logs import load_rssi_log
from rssiloc.services.runtime.geo.frame import geodesic_distance_m
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from rssiloc.services.sensor.bands import parse_band
from tests.harness import REPO, child_env
from tests.support.rtl_power_synth import BIN, CHANNEL, rtl_power_log

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]
OFFSET_S = 12.3
LOCAL = ["--no-multicast-scouting"]  # the default peer on a loopback port: no router needed


def run(*argv: str) -> subprocess.CompletedProcess[str]:
    env = {**child_env(), "TZ": "UTC"}  # rtl_power's stamps are the local time of its host: UTC here
    return subprocess.run([sys.executable, "-m", "rssiloc", *argv], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=100, stdin=subprocess.DEVNULL)


def collect_scans(sock: socket.socket, out: list[tuple[int, int]], done: threading.Event) -> None:
    """(time_usec, channel 0 centi-dB) of every RSSI_SCAN arriving on the socket, until `done` and quiet (read as
    they come: a file is converted faster than a socket's buffer holds)."""
    parser = mavlink_dialect.load().MAVLink(None)
    sock.settimeout(0.2)
    while True:
        try:
            buf, _ = sock.recvfrom(2000)
        except TimeoutError:
            if done.is_set():
                return
            continue
        msg = parser.decode(bytearray(buf))
        if msg.get_type() == "RSSI_SCAN":
            out.append((int(msg.time_usec), int(msg.rssi[0])))


def test_the_sensors_log_joins_with_the_flight_log_and_locates(tmp_path: Path) -> None:
    scan, log, joined = tmp_path / "rtl_power.csv", tmp_path / "sensor.csv", tmp_path / "joined.csv"
    tx = rtl_power_log(scan, OFFSET_S, UTC)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)  # as much as the kernel allows
    sock.bind(("127.0.0.1", 0))
    sent: list[tuple[int, int]] = []
    done = threading.Event()
    reader = threading.Thread(target=collect_scans, args=(sock, sent, done), daemon=True)
    reader.start()
    try:
        res = run("sensor", "--rtl-power", str(scan), "--channel", CHANNEL, "--csv-log", str(log),
                  "--mavlink", f"udpout:127.0.0.1:{sock.getsockname()[1]}", *LOCAL)
    finally:
        done.set()
        reader.join(10)
        sock.close()
    assert res.returncode == 0, res.stderr

    with log.open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["time_utc", "channel", "rssi_dbm"]
    lines = scan.read_text().splitlines()
    assert len(rows) == len(lines) > 200  # one window per rtl_power line, one channel
    # the log holds what went out as RSSI_SCAN, reading for reading, in order (UDP may drop a datagram on a
    # loaded machine; none is dropped from the log)
    logged = [(round(datetime.fromisoformat(r["time_utc"].replace("Z", "+00:00")).timestamp() * 1e6),
               round(float(r["rssi_dbm"]) * 100)) for r in rows]
    at = {scan: i for i, scan in enumerate(logged)}
    assert len(sent) >= len(logged) // 2 and all(s in at for s in sent)
    assert [at[s] for s in sent] == sorted(at[s] for s in sent)
    assert f"'csv_rows': {len(rows)}" in res.stderr

    readings = load_rssi_log(log, [parse_band(CHANNEL)])
    assert readings.rssi_db.size == len(rows)

    res = run("join", str(BIN), str(log), "-o", str(joined), "--json")
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout)
    assert abs(info["offset_s"] - (OFFSET_S + 0.5)) <= 3.0 and info["offset_source"] == "estimated"
    est = run("estimate", str(joined), "--json")
    assert est.returncode == 0, est.stderr
    (e,) = json.loads(est.stdout)["estimates"]
    err = geodesic_distance_m(e["lat"], e["lon"], *tx)
    print(f"sensor log: {len(rows)} rows, offset {info['offset_s']:+.2f} s (truth {OFFSET_S} + 0.5), "
          f"estimate {err:.1f} m off")
    assert err < 40.0

    before = log.read_bytes()
    again = run("sensor", "--rtl-power", str(scan), "--channel", CHANNEL, "--csv-log", str(log),
                "--mavlink", "udpout:127.0.0.1:9", *LOCAL)
    assert again.returncode == 2 and "refusing to overwrite" in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1 and log.read_bytes() == before

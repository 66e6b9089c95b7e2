"""The simulator's `--mavlink` takes any pymavlink connection string: over TCP into ingest, every reading arrives,
with the aircraft's attitude (ATTITUDE) attached at the scan's time."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from tests.harness import LocalBus, Waiter, free_port

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]


def test_simulator_over_tcp_into_ingest(bus: LocalBus, tmp_path: Path) -> None:
    port = free_port()
    samples = Waiter()
    Bus(bus.session).subscribe(keys.rssi_all(), RssiSample, samples)
    ingest = bus.start("ingest", "rssiloc.services.ingest", "--mavlink", f"tcpin:127.0.0.1:{port}")
    bus.wait_alive("ingest", proc=ingest)
    csv_path = tmp_path / "f.csv"
    sim = bus.start("simulator", "rssiloc.services.simulator", "--scenario", "demo", "--seed", "6", "--duration", "240",
                    "--speed", "60", "--mavlink", f"tcp:127.0.0.1:{port}", "--csv", str(csv_path))
    assert sim.wait(90) == 0, sim.log()
    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    expected = {(round(float(r["time_s"]) * 1e6), int(r["channel"]), float(r["rssi_dbm"])) for r in rows}
    attitude = {(round(float(r["time_s"]) * 1e6), int(r["channel"])): (float(r["roll_deg"]), float(r["pitch_deg"]),
                                                                       float(r["yaw_deg"])) for r in rows}
    assert samples.wait(lambda: len(samples.items) >= len(expected), 30), (len(samples.items), len(expected))
    got = {(m.t_ns // 1000, m.channel, round(m.rssi_dbm, 2)) for _k, m in samples.items}
    assert got == {(t, ch, round(r, 2)) for t, ch, r in expected}
    assert len(samples.items) == len(expected)  # each once
    # every scan has an ATTITUDE within 0.1 s before it on the link: ingest's value (rounded to 0.1 deg) equals the
    # simulator's (CSV, 0.01 deg) within those roundings, the MAVLink float's and the boot-ms clock's resolution
    for _k, m in samples.items:
        assert m.roll_deg is not None and m.pitch_deg is not None and m.yaw_deg is not None
        roll, pitch, yaw = attitude[(m.t_ns // 1000, m.channel)]
        assert abs(m.roll_deg - roll) < 0.07 and abs(m.pitch_deg - pitch) < 0.07
        assert abs((m.yaw_deg - yaw + 180.0) % 360.0 - 180.0) < 0.07

"""The whole onboard chain on the simulator: `rssiloc simulate --sensor-serial PTY` prints the paper's
microcontroller lines on a pseudo-terminal and the autopilot's MAVLink into a router endpoint; `rssiloc sensor`
reads the lines, hears SYSTEM_TIME and sends one RSSI_SCAN per 1 s window as component 191 into the same router;
ingest hears both through it and publishes samples; an estimator locates the target from them.

The router is a miniature mavlink-routerd (what a companion computer runs): every datagram from one endpoint goes
to all the others.
"""

from __future__ import annotations

import csv
import socket
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Estimate, RssiSample, ServiceStatus
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from tests.harness import Waiter, free_port, local_bus

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]
SPEED = 10.0  # x real time: 1 s of flight is 100 ms here, so a scheduling hiccup of this shared machine is < 0.3 s
DURATION_S = 150.0  # of flight: take-off and the first loiter, ~15 s here


class UdpRouter:
    """Forwards every datagram to every other peer it has heard, and to the fixed `to` endpoints."""

    def __init__(self, to: list[tuple[str, int]]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.peers: set[tuple[str, int]] = set(to)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            self.peers.add(addr)
            for peer in list(self.peers):
                if peer != addr:
                    self.sock.sendto(data, peer)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        self.sock.close()


@pytest.fixture
def router() -> Iterator[tuple[UdpRouter, int]]:
    ingest_port = free_port(socket.SOCK_DGRAM)
    r = UdpRouter([("127.0.0.1", ingest_port)])
    try:
        yield r, ingest_port
    finally:
        r.close()


def test_sensor_mavlink_ingest_estimator_on_the_simulator(tmp_path: Path, router: tuple[UdpRouter, int]) -> None:
    """Scans without position (INT32_MAX): ingest interpolates GLOBAL_POSITION_INT, as with a real sensor."""
    hub, ingest_port = router
    pty = tmp_path / "ttyRSSI"
    with local_bus(tmp_path) as bus:
        me = Bus(bus.session)
        samples, estimates, status = Waiter(), Waiter(), Waiter()
        me.subscribe(keys.rssi_all("v1"), RssiSample, samples)
        me.subscribe(keys.estimate_all(site="onboard"), Estimate, estimates)
        me.subscribe(keys.status("v1", "sensor"), ServiceStatus, status)
        bus.start("ingest", "rssiloc", "ingest", "--mavlink", f"udpin:127.0.0.1:{ingest_port}")
        bus.start("estimator", "rssiloc", "estimator", "--site", "onboard", "--method", "ml", "--every", "50")
        sensor = bus.start("sensor", "rssiloc", "sensor", "--serial", f"{pty},115200",
                           "--mavlink", f"udpout:127.0.0.1:{hub.port}", "--status-period-s", "0.5")
        for name in ("ingest", "estimator", "sensor"):
            bus.wait_alive(name)
        sim = bus.start("simulator", "rssiloc", "simulate", "--scenario", "demo", "--seed", "2", "--speed",
                        str(SPEED), "--duration", str(DURATION_S), "--mavlink", f"udpout:127.0.0.1:{hub.port}",
                        "--sensor-serial", str(pty), "--csv", str(tmp_path / "flight.csv"))
        assert sim.wait(120) == 0, sim.log()[-3000:]
        with open(tmp_path / "flight.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        truth = {(round(float(r["time_s"]) * 1e9), int(r["channel"])): float(r["rssi_dbm"]) for r in rows}
        assert samples.wait(lambda: len(samples.items) >= 0.95 * len(truth), 20), (len(samples.items), len(truth))
        assert estimates.wait(lambda: bool(estimates.items), 30), bus.procs[1].log()[-3000:]
        assert sensor.running()

    # every sample is a reading the simulated sensor printed, at its time (the autopilot's clock via SYSTEM_TIME:
    # within 0.3 s of flight, 30 ms here at 10x), in its channel, with its value. The first scan is the exception:
    # before the second SYSTEM_TIME the sensor cannot know that this autopilot's clock runs at 10x.
    got = sorted((msg for _key, msg in samples.items), key=lambda s: s.t_ns)
    assert len({(s.t_ns, s.channel) for s in got}) == len(got)
    times = sorted({t for t, _c in truth})
    first = got[0].t_ns
    for s in got:
        nearest = min(times, key=lambda t: abs(t - s.t_ns))
        assert abs(nearest - s.t_ns) < (1.0e9 if s.t_ns == first else 0.3e9), (s.t_ns, nearest)
        assert truth[(nearest, s.channel)] == s.rssi_dbm
    counters = status.items[-1][1].counters
    assert counters["windows"] == counters["scans_sent"] >= 0.95 * len(times)
    assert counters["system_times"] > 0 and counters.get("windows_host_clock", 0) == 0
    assert counters["unit_dbm"] == 1

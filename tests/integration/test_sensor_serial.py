"""`rssiloc sensor --serial` through a real pseudo-terminal pair: garbage, an overlong line, a line cut by a
disconnect, the device gone and back (reopened, counted); the test plays the autopilot on UDP (HEARTBEAT,
SYSTEM_TIME, GLOBAL_POSITION_INT, ATTITUDE), and checks the RSSI_SCAN that reach `--mavlink-out` (system 3,
component 191, position filled: `--with-position`) and the RssiSamples on Zenoh (`--zenoh-publish`, with the
attitude): one per window, each the maximum of its window's readings."""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import socket
import threading
import time
import tty
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample, ServiceStatus
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from rssiloc.services.runtime.mavlink.attitude_track import MAX_GAP_S as ATTITUDE_MAX_GAP_S
from tests.harness import Waiter, local_bus, wait_until

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]
SYSID = 3
GROUP_S = 0.5  # one burst of readings per window


class Autopilot:
    """HEARTBEAT, SYSTEM_TIME and GLOBAL_POSITION_INT at 10 Hz to whoever sent us a datagram (the sensor's
    heartbeat), as a router endpoint would relay them."""

    def __init__(self) -> None:
        self.mod = mavlink_dialect.load()
        self.mav = self.mod.MAVLink(None, SYSID, self.mod.MAV_COMP_ID_AUTOPILOT1)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.stop = threading.Event()
        self.boot = time.monotonic()
        self.sent_s: list[float] = []  # monotonic time of each round of frames
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _frame(self, msg: Any) -> bytes:
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def _run(self) -> None:
        peer = None
        m = self.mod
        while not self.stop.wait(0.1):
            with contextlib.suppress(BlockingIOError):
                _data, peer = self.sock.recvfrom(2000)
            if peer is None:
                continue
            boot_ms = round((time.monotonic() - self.boot) * 1000)
            self.sent_s.append(time.monotonic())
            for msg in (self.mav.heartbeat_encode(m.MAV_TYPE_FIXED_WING, m.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4),
                        self.mav.system_time_encode(time.time_ns() // 1000, boot_ms),
                        self.mav.global_position_int_encode(boot_ms, 408_000_000 + boot_ms, 293_000_000,
                                                            150_000, 50_000, 0, 0, 0, 0),
                        self.mav.attitude_encode(boot_ms, math.radians(5), math.radians(-2), math.radians(170),
                                                 0, 0, 0)):
                self.sock.sendto(self._frame(msg), peer)

    def longest_gap_s(self) -> float:
        """The longest wall time between two rounds of frames (a loaded machine stalls this thread)."""
        t = self.sent_s
        return max((b - a for a, b in itertools.pairwise(t)), default=0.0)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        self.sock.close()


class Pty:
    """A pseudo-terminal whose slave is reachable at `link` (as udev's /dev/serial/by-id/... names a device)."""

    def __init__(self, link: Path) -> None:
        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.slave_name = os.ttyname(slave)
        os.close(slave)  # the sensor opens it by name; the master keeps the pair alive
        link.unlink(missing_ok=True)
        link.symlink_to(self.slave_name)

    def write(self, data: bytes) -> int:
        return os.write(self.master, data)

    def close(self) -> None:
        os.close(self.master)


@pytest.fixture
def autopilot() -> Iterator[Autopilot]:
    ap = Autopilot()
    try:
        yield ap
    finally:
        ap.close()


def burst(pty: Pty, k: int) -> int:
    """One window's readings: channel 0 peaks at -(60 + k), channel 1 at -(40 + k)."""
    return pty.write(f"0,-{90 + k}.5\r\n0,-{60 + k}\r\n1,-{40 + k}\r\n0,-{75 + k}\r\n".encode())


def test_serial_lines_to_rssi_scan_and_samples(tmp_path: Path, autopilot: Autopilot) -> None:
    link = tmp_path / "ttyUSB0"
    pty = Pty(link)
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    out.bind(("127.0.0.1", 0))
    out.settimeout(0.2)
    with local_bus(tmp_path) as bus:
        me = Bus(bus.session)
        samples, status = Waiter(), Waiter()
        me.subscribe(keys.rssi_all(f"v{SYSID}"), RssiSample, samples)
        me.subscribe(keys.status(f"v{SYSID}", "sensor"), ServiceStatus, status)
        sensor = bus.start("sensor", "rssiloc", "sensor", "--serial", f"{link},57600", "--window-s", str(GROUP_S),
                           "--mavlink", f"udpout:127.0.0.1:{autopilot.port}", "--with-position", "--zenoh-publish",
                           "--mavlink-out", f"udpout:127.0.0.1:{out.getsockname()[1]}", "--status-period-s", "0.1")
        bus.wait_alive("sensor")

        def counter(name: str) -> int:
            return status.items[-1][1].counters.get(name, 0) if status.items else 0

        wait_until(lambda: counter("fixes") > 0 and counter("system_times") > 0, 20, "no autopilot", [sensor])
        written = pty.write(b"hello from the bootloader\r\n\xff\xfe\x00junk\r\n" + b"9" * 600 + b"\r\n")
        def window_closed(k: int) -> None:  # one burst per window: the next waits for this one's readings
            got = samples.wait(lambda: {(0, -(60.0 + k)), (1, -(40.0 + k))} <=
                               {(s.channel, s.rssi_dbm) for _k, s in samples.items}, 10)
            assert got, f"burst {k} was never published"

        for k in range(3):
            written += burst(pty, k)
            window_closed(k)
        written += pty.write(b"1,-8")  # the start of a line, then the cable is pulled
        wait_until(lambda: counter("bytes") == written, 10, "the partial line was not read", [sensor])
        pty.close()
        wait_until(lambda: counter("disconnects") == 1, 10, "no disconnect seen", [sensor])
        pty = Pty(link)  # plugged in again: a new device at the same name
        wait_until(lambda: counter("reopens") == 1, 10, "not reopened", [sensor])
        for k in range(3, 6):
            burst(pty, k)
            window_closed(k)
        want = {(0, -(60.0 + k)) for k in range(6)} | {(1, -(40.0 + k)) for k in range(6)}
        assert samples.wait(lambda: {(s.channel, s.rssi_dbm) for _k, s in samples.items} >= want, 10), \
            sorted((s.channel, s.rssi_dbm) for _k, s in samples.items)
        scans: list[Any] = []
        mod = mavlink_dialect.load()
        parser = mod.MAVLink(None)
        deadline = time.monotonic() + 5
        while len(scans) < 6 and time.monotonic() < deadline:
            try:
                buf, _ = out.recvfrom(2000)
            except TimeoutError:
                continue
            msg = parser.decode(bytearray(buf))
            if msg.get_type() == "RSSI_SCAN":
                assert (msg.get_srcSystem(), msg.get_srcComponent()) == (SYSID, mod.MAV_COMP_ID_ONBOARD_COMPUTER)
                scans.append(msg)
        wait_until(lambda: counter("windows") >= 6, 5, "windows not counted", [sensor])
        counters = status.items[-1][1].counters
        pty.close()
    out.close()

    # one scan per burst, the maximum of each channel, the position from the autopilot's fixes
    assert [(m.rssi[0], m.rssi[1]) for m in scans] == [(-100 * (60 + k), -100 * (40 + k)) for k in range(6)]
    assert all(m.rssi[2:] == [2**15 - 1] * 6 for m in scans)
    assert all(40.8 <= m.lat / 1e7 <= 40.81 and m.lon == 293_000_000 for m in scans)
    got = [s for _k, s in samples.items]
    assert len(got) == 12 and all(40.8 <= s.lat <= 40.81 for s in got)
    attitudes = {(s.roll_deg, s.pitch_deg, s.yaw_deg) for s in got}
    if autopilot.longest_gap_s() <= ATTITUDE_MAX_GAP_S:
        assert attitudes == {(5.0, -2.0, 170.0)}  # the autopilot's ATTITUDE
    else:  # this test's autopilot stalled longer than the rule allows to bridge: those scans rightly carry none
        assert attitudes <= {(5.0, -2.0, 170.0), (None, None, None)} and (5.0, -2.0, 170.0) in attitudes
    assert counters["rejected_garbage"] == 2 and counters["overlong_lines"] == 1
    assert counters["partial_lines"] == 1 and counters["disconnects"] == 1 and counters["reopens"] == 1
    assert counters["windows"] == 6 and counters["samples_published"] == 12 and counters["unit_dbm"] == 1
    assert counters.get("windows_host_clock", 0) == 0 and counters.get("scans_without_position", 0) == 0

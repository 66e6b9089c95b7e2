"""`python -m rssiloc simulate` as the autopilot of a real link: a stock pymavlink peer (built from the XML, not the
project's code) on UDP sees ArduPilot's HEARTBEAT, switches the simulator to GUIDED (by --guided-after, or by
SET_MODE), sends MISSION_ITEM_INT current=2, gets MISSION_ACK accepted, and the aircraft then flies toward the
target; garbage datagrams on the link do not kill it."""

from __future__ import annotations

import json
import math
import socket
import subprocess
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from rssiloc.schemas import keys
from rssiloc.schemas.messages import ServiceStatus
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from tests.harness import LocalBus, Waiter, free_port, wait_until
from tests.stock_mavlink import build_stock_dialect

GUIDED_COPTER, GUIDED_PLANE = 4, 15


class Peer:
    """A ground station on 127.0.0.1:port, talking the stock dialect, answering to whoever sent last."""

    def __init__(self, mod: ModuleType, port: int) -> None:
        self.mod = mod
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.parser = mod.MAVLink(None, 255, 190)
        self.parser.robust_parsing = True
        self.enc = mod.MAVLink(None, 255, 190)
        self.enc.WIRE_PROTOCOL_VERSION = "2.0"
        self.addr: Any = None

    def recv(self, until: float) -> list[Any]:
        out: list[Any] = []
        while time.monotonic() < until:
            try:
                data, self.addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            out += [m for m in (self.parser.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
            if out:
                return out
        return out

    def wait_for(self, predicate: Any, timeout: float) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for m in self.recv(deadline):
                if predicate(m):
                    return m
        raise AssertionError("the expected message never came")

    def latest(self, kind: str, seconds: float) -> Any:
        """Read everything for `seconds` (the socket queues what came meanwhile); the last `kind` message."""
        last = None
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            for m in self.recv(deadline):
                if m.get_type() == kind:
                    last = m
        assert last is not None, f"no {kind} in {seconds} s"
        return last

    def send(self, msg: Any) -> None:
        self.sock.sendto(msg.pack(self.enc), self.addr)

    def raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)


def position(m: Any) -> tuple[float, float]:
    return m.lat / 1e7, m.lon / 1e7


def dist_m(a: tuple[float, float], b: tuple[float, float]) -> float:
    dn = (a[0] - b[0]) * 111_320.0
    de = (a[1] - b[1]) * 111_320.0 * math.cos(math.radians(a[0]))
    return math.hypot(dn, de)


# one worker for this module under make test's --dist loadgroup: otherwise each worker that ran one of its tests
# built the module-scoped stock dialect (mavgen) again
pytestmark = pytest.mark.xdist_group("guided-sim-process")


@pytest.fixture(scope="module")
def stock(tmp_path_factory: pytest.TempPathFactory) -> ModuleType:
    return build_stock_dialect(tmp_path_factory.mktemp("stock"), "stock_guided")


def fly_to(peer: Peer, mod: ModuleType, target: tuple[float, float], timeout: float) -> Any:
    """Send MISSION_ITEM_INT current=2 to (lat, lon) at 50 m above home; the MISSION_ACK."""
    peer.send(mod.MAVLink_mission_item_int_message(
        1, 1, 0, mod.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mod.MAV_CMD_NAV_WAYPOINT, 2, 0, 0.0, 0.0, 0.0, math.nan,
        round(target[0] * 1e7), round(target[1] * 1e7), 50.0, mod.MAV_MISSION_TYPE_MISSION))
    return peer.wait_for(lambda m: m.get_type() == "MISSION_ACK", timeout)


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_guided_after_heartbeat_mission_item_ack_and_flight_toward_the_target(bus: LocalBus, stock: ModuleType,
                                                                              tmp_path: Path) -> None:
    mod = stock
    port = free_port(socket.SOCK_DGRAM)
    peer = Peer(mod, port)
    status = Waiter()
    Bus(bus.session).subscribe(keys.status("v1", "simulator"), ServiceStatus, status)
    proc = bus.start("simulator", "rssiloc.services.simulator", "--scenario", "afar", "--seed", "2",
                     "--guided-after", "20", "--speed", "10", "--duration", "200",
                     "--mavlink", f"udpout:127.0.0.1:{port}")
    try:
        bus.wait_alive("simulator", 1, timeout=60, proc=proc)
        hb = peer.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 30)
        assert (hb.type, hb.autopilot) == (mod.MAV_TYPE_QUADROTOR, mod.MAV_AUTOPILOT_ARDUPILOTMEGA)
        assert hb.base_mode & mod.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.base_mode & mod.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.custom_mode != GUIDED_COPTER  # AUTO before the pilot's switch
        peer.raw(b"\xfd\x09garbage that is no frame \x00\xff" * 3)  # the link carries junk: the simulator stays up
        peer.raw(b"\xfe\x05\x00\x01\x01\x00\x01\x02\x03\x04\x05\xaa\xbb")  # a v1 frame with a bad CRC
        # a go-to before GUIDED is refused, as ArduPilot refuses it
        early = fly_to(peer, mod, (35.7290, -78.6955), 10)
        assert early.type == mod.MAV_MISSION_ERROR
        peer.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                      and m.custom_mode == GUIDED_COPTER, 30)
        gpi = peer.wait_for(lambda m: m.get_type() == "GLOBAL_POSITION_INT", 10)
        start = position(gpi)
        target = (start[0] + 120.0 / 111_320.0, start[1] + 80.0 / (111_320.0 * math.cos(math.radians(start[0]))))
        ack = fly_to(peer, mod, target, 10)
        assert ack.type == mod.MAV_MISSION_ACCEPTED and ack.target_system == 255 and ack.target_component == 190
        d0 = dist_m(start, target)
        # 15 sim seconds at 10x: a 10 m/s multirotor covers ~100 m of the ~144 m
        later = position(peer.latest("GLOBAL_POSITION_INT", 1.5))
        assert dist_m(later, target) < d0 - 50.0, (d0, dist_m(later, target))
        assert proc.popen.poll() is None, proc.log()
        # its status counts the junk and the commands
        assert status.wait(lambda: any(m.counters.get("bad_frames", 0) >= 2
                                       and m.counters.get("commands_accepted", 0) == 1
                                       and m.counters.get("commands_rejected", 0) == 1 for _k, m in status.items), 10)
    finally:
        peer.sock.close()
        assert proc.stop() == 0, proc.log()
    assert "bad_frames" in proc.log()


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_set_mode_and_reposition_from_the_link_on_a_fixed_wing(bus: LocalBus, stock: ModuleType,
                                                               tmp_path: Path) -> None:
    mod = stock
    port = free_port(socket.SOCK_DGRAM)
    peer = Peer(mod, port)
    truth, csv = tmp_path / "truth.json", tmp_path / "flight.csv"
    proc = bus.start("simulator", "rssiloc.services.simulator", "--scenario", "afar", "--seed", "3",
                     "--airframe", "fixed-wing", "--accept-commands", "--speed", "10", "--duration", "300",
                     "--mavlink", f"udpout:127.0.0.1:{port}", "--truth", str(truth), "--csv", str(csv))
    try:
        bus.wait_alive("simulator", 1, timeout=60, proc=proc)
        hb = peer.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 30)
        assert hb.type == mod.MAV_TYPE_FIXED_WING
        peer.send(mod.MAVLink_set_mode_message(1, mod.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED_PLANE))
        ack = peer.wait_for(lambda m: m.get_type() == "COMMAND_ACK", 10)
        assert (ack.command, ack.result) == (11, mod.MAV_RESULT_ACCEPTED)  # ArduPilot acks SET_MODE by its msg id
        peer.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                      and m.custom_mode == GUIDED_PLANE, 10)
        gpi = peer.wait_for(lambda m: m.get_type() == "GLOBAL_POSITION_INT", 10)
        start = position(gpi)
        home_amsl = (gpi.alt - gpi.relative_alt) / 1000.0
        target = (start[0] + 400.0 / 111_320.0, start[1])
        peer.send(mod.MAVLink_command_int_message(1, 1, mod.MAV_FRAME_GLOBAL_INT, mod.MAV_CMD_DO_REPOSITION, 0, 0,
                                                  -1.0, 0.0, 80.0, 0.0, round(target[0] * 1e7),
                                                  round(target[1] * 1e7), home_amsl + 60.0))
        ack = peer.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == mod.MAV_CMD_DO_REPOSITION, 10)
        assert ack.result == mod.MAV_RESULT_ACCEPTED
        d0 = dist_m(start, target)
        later = position(peer.latest("GLOBAL_POSITION_INT", 1.5))
        assert dist_m(later, target) < d0 - 100.0, (d0, dist_m(later, target))
        # the pilot takes it back: AUTO by MAV_CMD_DO_SET_MODE; a go-to is then refused
        peer.send(mod.MAVLink_command_long_message(1, 1, mod.MAV_CMD_DO_SET_MODE, 0,
                                                   float(mod.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), 10.0, 0, 0, 0, 0, 0))
        ack = peer.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == mod.MAV_CMD_DO_SET_MODE, 10)
        assert ack.result == mod.MAV_RESULT_ACCEPTED
        refused = fly_to(peer, mod, target, 10)
        assert refused.type == mod.MAV_MISSION_ERROR
    finally:
        peer.sock.close()
        assert proc.stop() == 0, proc.log()
    # the files of the flight as flown: the truth (scans so far) and the offline CSV of its samples
    t = json.loads(truth.read_text())
    assert t["scenario"] == "afar" and t["airframe"]["v_min"] == 15.0 and t["n_scans"] > 10
    rows = csv.read_text().splitlines()
    assert rows[0] == "time_s,lat,lon,alt_m,channel,rssi_dbm,roll_deg,pitch_deg,yaw_deg"
    assert len(rows) - 1 == 2 * t["n_scans"]  # the rover and the beacon read on every scan here


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_over_tcp_the_simulator_reads_the_stream_it_sends_on(bus: LocalBus, stock: ModuleType, tmp_path: Path) -> None:
    mod = stock
    port = free_port()
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", port))
    server.listen(1)
    server.settimeout(60)
    fence = tmp_path / "afar.geojson"
    proc = bus.start("simulator", "rssiloc.services.simulator", "--scenario", "afar", "--seed", "4",
                     "--accept-commands", "--speed", "10", "--duration", "120", "--write-fence", str(fence),
                     "--mavlink", f"tcp:127.0.0.1:{port}")
    conn, _ = server.accept()
    conn.settimeout(0.2)
    parser = mod.MAVLink(None, 255, 190)
    parser.robust_parsing = True
    enc = mod.MAVLink(None, 255, 190)
    enc.WIRE_PROTOCOL_VERSION = "2.0"

    def wait_for(predicate: Any, timeout: float) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                data = conn.recv(65536)
            except TimeoutError:
                continue
            for m in parser.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA" and predicate(m):
                    return m
        raise AssertionError("the expected message never came")

    try:
        wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 30)
        frame = mod.MAVLink_set_mode_message(1, mod.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED_COPTER).pack(enc)
        conn.sendall(b"\x00junk" + frame[:7])  # junk, then a frame split over two writes
        # the simulator's next heartbeat between them: its loop ran and read the first part on its own
        wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 10)
        conn.sendall(frame[7:])
        ack = wait_for(lambda m: m.get_type() == "COMMAND_ACK", 10)
        assert (ack.command, ack.result) == (11, mod.MAV_RESULT_ACCEPTED)
        hb = wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                      and m.custom_mode == GUIDED_COPTER, 10)
        assert hb.type == mod.MAV_TYPE_QUADROTOR
        conn.close()  # the ground station goes away: the flight goes on, the reading stops
        wait_until(lambda: "closed the stream" in proc.log(), 10, "the simulator never saw the stream close")
        with pytest.raises(subprocess.TimeoutExpired):  # and it flies on: it does not exit
            proc.popen.wait(0.5)
        assert proc.log().count("EOF on TCP socket") <= 1  # not once per step
    finally:
        conn.close()
        server.close()
        assert proc.stop() == 0, proc.log()
    assert "closed the stream" in proc.log()
    doc = json.loads(fence.read_text())
    ring = doc["geometry"]["coordinates"][0]
    assert doc["geometry"]["type"] == "Polygon" and len(ring) == 5 and ring[0] == ring[-1]
    assert all(-78.70 < lon < -78.69 and 35.72 < lat < 35.73 for lon, lat in ring)  # lon, lat order (RFC 7946)

"""Issue 15 item 3 end to end: ingest as a process between a stock-pymavlink autopilot (built from the XML by
pymavlink's mavgen, not the project's code) on real UDP or TCP and a Zenoh session of the test's own.

The peer plays an ArduPlane: HEARTBEAT (component 1), SYSTEM_TIME and GLOBAL_POSITION_INT, and RSSI_SCAN from the
onboard computer (component 191); it records every frame ingest sends it and answers MISSION_ITEM_INT current=2 with
MISSION_ACK, as ArduPilot does (or never, to see the timeout)."""

from __future__ import annotations

import hashlib
import math
import os
import select
import socket
import threading
import time
import tty
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import msgspec
import pytest

from rssiloc.schemas import keys
from rssiloc.schemas.messages import AutopilotState, GuidanceAck, GuidanceCommand, RssiSample, ServiceStatus
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.fleet import command_auth
from tests.harness import LocalBus, Proc, Waiter, free_port, wait_until
from tests.stock_mavlink import build_stock_dialect
from tests.support.fences import envelope_flags, write_box

T0_US = 1_700_000_000_000_000
BOOT0_MS = 60_000
NO = 32767
LAT0, LON0 = 408_075_681, 293_642_849
HOME_AMSL_MM = 412_000
GUIDED, RTL = 15, 11  # ArduPlane custom_mode
FENCE_HALF_M = 2000.0  # the commands' target (40.81, 29.365) is 270 m north of the start


# one worker for this module under make test's --dist loadgroup: otherwise each worker that ran one of its tests
# built the module-scoped stock dialect (mavgen) again
pytestmark = pytest.mark.xdist_group("guidance-ingest-link")


@pytest.fixture(scope="module")
def stock(tmp_path_factory: pytest.TempPathFactory) -> ModuleType:
    return build_stock_dialect(tmp_path_factory.mktemp("stock"))


class Peer:
    """The autopilot end of the link (UDP: its own socket sending to ingest's udpin port; TCP: a server that ingest
    dials; serial: the master side of a pseudo-terminal whose slave ingest opens as DEVICE,BAUD)."""

    def __init__(self, stock: ModuleType, kind: str, answer: bool = True, key: bytes | None = None) -> None:
        self.stock = stock
        self.answer = answer
        self.ap = stock.MAVLink(None, srcSystem=1, srcComponent=1)
        self.sensor = stock.MAVLink(None, srcSystem=1, srcComponent=191)
        self.parser = stock.MAVLink(None)
        if key is not None:  # the autopilot signs its stream, and takes signed frames only (ArduPilot's SIGNING)
            for n, mav in enumerate((self.ap, self.sensor)):
                mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = key, True, n
                mav.signing.timestamp = int((time.time() - 1_420_070_400) * 100_000)
            self.parser.signing.secret_key = key  # no allow_unsigned_callback: an unsigned frame is bad data
        self.kind = kind
        self.port = free_port(socket.SOCK_DGRAM if kind == "udp" else socket.SOCK_STREAM)
        self.cond = threading.Condition()
        self.received: list[Any] = []
        self.datagrams = 0
        self._stop = threading.Event()
        self._conn: socket.socket | None = None
        self._lock = threading.Lock()
        if kind == "serial":
            self.master, self.slave = os.openpty()
            tty.setraw(self.slave)  # no echo, no line discipline: bytes as a serial port carries them
            self.device = os.ttyname(self.slave)
            self.sock = socket.socket()  # unused; keeps close() uniform
        elif kind == "udp":
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind(("127.0.0.1", 0))
            self.sock.settimeout(0.1)
        else:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind(("127.0.0.1", self.port))
            self.sock.listen(1)
        self._thread = threading.Thread(target=self._rx, daemon=True)
        self._thread.start()

    @property
    def conn_spec(self) -> str:
        if self.kind == "serial":
            return f"{self.device},115200"
        return f"udpin:127.0.0.1:{self.port}" if self.kind == "udp" else f"tcp:127.0.0.1:{self.port}"

    def _raw(self, data: bytes) -> None:
        with self._lock:
            if self.kind == "serial":
                view = memoryview(data)
                while view:
                    view = view[os.write(self.master, view):]
            elif self.kind == "udp":
                self.sock.sendto(data, ("127.0.0.1", self.port))
            else:
                assert self._conn is not None
                self._conn.sendall(data)

    def send(self, mav: Any, msg: Any) -> None:
        self._raw(bytes(msg.pack(mav)))
        mav.seq = (mav.seq + 1) % 256

    def heartbeat(self, custom_mode: int, autopilot: int = 3, mav_type: int = 1) -> None:
        """ArduPilot (3) flying a fixed wing (1) by default; PX4 is autopilot 12."""
        self.send(self.ap, self.ap.heartbeat_encode(mav_type, autopilot, 1 | 128, custom_mode, 4))

    def flight(self, i: int) -> int:
        """Second i of the flight: SYSTEM_TIME, a fix, a scan from the onboard computer. Returns the scan's t_ns."""
        t_us = T0_US + i * 1_000_000
        boot = BOOT0_MS + i * 1000
        self.send(self.ap, self.ap.system_time_encode(t_us, boot))
        self.send(self.ap, self.ap.global_position_int_encode(boot, LAT0 + 90 * i, LON0, HOME_AMSL_MM + 40_000,
                                                              40_000, 0, 1000, 0, 9000))
        self.scan(i)
        return t_us * 1000

    def scan(self, i: int, step_us: int = 1_000_000) -> int:
        t_us = T0_US + i * step_us
        lat = LAT0 + 90 * i * step_us // 1_000_000  # 10 m/s north
        self.send(self.sensor, self.sensor.rssi_scan_encode(t_us, lat, LON0, HOME_AMSL_MM + 40_000, 40_000,
                                                            [-6000 - i % 3000, NO, NO, NO, NO, NO, NO, NO]))
        return t_us * 1000

    def _rx(self) -> None:
        if self.kind == "tcp":
            self.sock.settimeout(0.1)
            while not self._stop.is_set() and self._conn is None:
                try:
                    conn, _ = self.sock.accept()
                except TimeoutError:
                    continue
                conn.settimeout(0.1)
                self._conn = conn
                with self.cond:
                    self.cond.notify_all()
        while not self._stop.is_set():
            try:
                if self.kind == "serial":
                    if not select.select([self.master], [], [], 0.1)[0]:
                        continue
                    data = os.read(self.master, 65535)
                else:
                    data = self.sock.recv(65535) if self.kind == "udp" else self._conn.recv(65535)  # type: ignore[union-attr]
            except (TimeoutError, OSError):
                continue
            if not data:
                return
            msgs = self.parser.parse_buffer(data) or []
            with self.cond:
                self.datagrams += 1
                self.received += msgs
                self.cond.notify_all()
            for m in msgs:
                if self.answer and m.get_type() == "MISSION_ITEM_INT" and m.current == 2:
                    self.send(self.ap, self.ap.mission_ack_encode(m.get_srcSystem(), m.get_srcComponent(),
                                                                  self.stock.MAV_MISSION_ACCEPTED, m.mission_type))
                elif self.answer and m.get_type() == "COMMAND_INT" and m.command == self.stock.MAV_CMD_DO_REPOSITION:
                    self.send(self.ap, self.ap.command_ack_encode(m.command, self.stock.MAV_RESULT_ACCEPTED, 0, 0,
                                                                  m.get_srcSystem(), m.get_srcComponent()))

    def connected(self, timeout: float) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: self.kind != "tcp" or self._conn is not None, timeout)

    def wait(self, predicate: Callable[[], bool], timeout: float) -> bool:
        with self.cond:
            return self.cond.wait_for(predicate, timeout)

    def of(self, kind: str) -> list[Any]:
        with self.cond:
            return [m for m in self.received if m.get_type() == kind]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        if self._conn is not None:
            self._conn.close()
        if self.kind == "serial":
            os.close(self.master)
            os.close(self.slave)
        self.sock.close()


class Watch:
    """The test's own Bus on the harness session: autopilot states, acks, samples and ingest's status of v1."""

    def __init__(self, bus: LocalBus, vehicle: str = "v1") -> None:
        self.me = Bus(bus.session)
        self.vehicle = vehicle
        self.states, self.acks, self.samples, self.status = Waiter(), Waiter(), Waiter(), Waiter()
        self.me.subscribe(keys.autopilot(vehicle), AutopilotState, self.states)
        self.me.subscribe(keys.guidance_ack(vehicle), GuidanceAck, self.acks)
        self.me.subscribe(keys.rssi(vehicle, 0), RssiSample, self.samples)
        self.me.subscribe(keys.status(vehicle, "ingest"), ServiceStatus, self.status)
        self.cmd_pub = self.me.declare_publisher(keys.guidance_command(vehicle), GuidanceCommand)

    def ingest_listens(self) -> bool:
        return bool(self.cmd_pub.matching_status.matching)  # a subscriber (ingest) matches the command key

    def command(self, seq: int, t_ns: int, **kw: Any) -> None:
        self.me.publish(keys.guidance_command(self.vehicle), GuidanceCommand(
            t_ns, self.vehicle, seq, 40.81, 29.365, 45.0, kw.get("radius", 70.0), kw.get("speed"), 0))

    def counters(self) -> dict[str, int]:
        with self.status.cond:
            return dict(self.status.items[-1][1].counters) if self.status.items else {}


@pytest.fixture
def peer_udp(stock: ModuleType) -> Iterator[Peer]:
    p = Peer(stock, "udp")
    yield p
    p.close()


def at_least(w: Waiter, n: int) -> Callable[[], bool]:
    return lambda: len(w.items) >= n


def start_ingest(bus: LocalBus, peer: Peer, *flags: str) -> Proc:
    """ingest on the peer's link; with --accept-commands, the envelope of a 4 km box about the flight and, unless a
    --command-key is given, --insecure-commands (issue 24)."""
    if "--accept-commands" in flags and "--fence" not in flags:
        fence = write_box(bus.log_dir / "fence.geojson", LAT0 / 1e7, LON0 / 1e7, FENCE_HALF_M)
        flags = (*flags, *envelope_flags(fence))
    if "--accept-commands" in flags and "--command-key" not in flags:  # the test plays the planner, unsigned
        flags = (*flags, "--insecure-commands")
    # the peer plays an autopilot that streams what it is given: ingest's stream requests (stream_requests.py, tested in
    # test_sitl_ingest.py) would be frames on the link that these tests count as commands
    proc = bus.start("ingest", "rssiloc.services.ingest", "--mavlink", peer.conn_spec, "--status-period-s", "0.2",
                     "--no-stream-requests", *flags)
    bus.wait_alive("ingest", proc=proc)
    assert peer.connected(20), proc.log()
    if peer.kind == "serial":  # pyserial flushes the input when it opens: write only once the port is open
        wait_until(lambda: f"serial:{peer.device}@115200 open" in proc.log(), 20, proc.log, watch=[proc])
    return proc


def fly_until_guided(peer: Peer, watch: Watch, proc: Proc, seconds: int = 3) -> int:
    """A few seconds of flight, then GUIDED heartbeats until ingest publishes them; the newest scan's t_ns."""
    t_ns = 0
    for i in range(seconds):
        t_ns = peer.flight(i)
    peer.heartbeat(GUIDED)
    assert watch.states.wait(lambda: any(s.guided for _, s in watch.states.items), 20), proc.log()
    return t_ns


@pytest.mark.integration
@pytest.mark.timeout(90)
@pytest.mark.parametrize("kind", ["udp", "tcp", "serial"])
def test_a_command_reaches_the_autopilot_as_mission_item_and_its_ack_comes_back(bus: LocalBus, stock: ModuleType,
                                                                               kind: str) -> None:
    peer = Peer(stock, kind)
    try:
        watch = Watch(bus)
        proc = start_ingest(bus, peer, "--accept-commands")
        t_ns = fly_until_guided(peer, watch, proc)
        wait_until(watch.ingest_listens, 20, "ingest never subscribed the command key", watch=[proc])
        peer.heartbeat(GUIDED)
        watch.command(5, t_ns, speed=None, radius=70.0)
        assert watch.acks.wait(lambda: len(watch.acks.items) == 1, 20), proc.log()
        ack = watch.acks.items[0][1]
        assert (ack.vehicle, ack.seq, ack.result, ack.command, ack.code) == ("v1", 5, "accepted", "mission-item", 0)
        assert ack.t_ns == t_ns  # the vehicle's source clock, not the wall clock
        (item,) = peer.of("MISSION_ITEM_INT")
        assert (item.get_srcSystem(), item.get_srcComponent()) == (255, 190)
        assert (item.target_system, item.target_component, item.current, item.frame, item.command) == \
            (1, 1, 2, stock.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, stock.MAV_CMD_NAV_WAYPOINT)
        assert (item.x, item.y, item.z, item.param3, item.seq, item.mission_type) == \
            (408100000, 293650000, 45.0, 70.0, 0, 0)
        assert math.isnan(item.param4)
        wait_until(lambda: watch.counters().get("commands_acked") == 1, 20, lambda: str(watch.counters()),
                   watch=[proc])
        counts = watch.counters()
        assert (counts["commands_sent"], counts["commands_timeout"], counts["commands_refused"]) == (1, 0, 0)
        assert proc.stop() == 0
    finally:
        peer.close()


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_an_autopilot_that_never_answers_gives_a_timeout_ack(bus: LocalBus, stock: ModuleType) -> None:
    peer = Peer(stock, "udp", answer=False)
    try:
        watch = Watch(bus)
        proc = start_ingest(bus, peer, "--accept-commands", "--command-ack-timeout-s", "1")
        t_ns = fly_until_guided(peer, watch, proc)
        wait_until(watch.ingest_listens, 20, "ingest never subscribed the command key", watch=[proc])
        peer.heartbeat(GUIDED)
        t0 = time.monotonic()
        watch.command(1, t_ns)
        assert peer.wait(lambda: len(peer.of("MISSION_ITEM_INT")) == 1, 20), proc.log()
        assert watch.acks.wait(lambda: len(watch.acks.items) == 1, 20), proc.log()
        waited = time.monotonic() - t0
        ack = watch.acks.items[0][1]
        assert (ack.seq, ack.result, ack.code) == (1, "timeout", None)
        assert waited >= 0.9  # no frame came after the command: the timeout fired on its own
        wait_until(lambda: watch.counters().get("commands_timeout") == 1, 20, lambda: str(watch.counters()),
                   watch=[proc])
        assert proc.stop() == 0
    finally:
        peer.close()


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_without_accept_commands_ingest_never_listens_nor_writes(bus: LocalBus, peer_udp: Peer) -> None:
    watch = Watch(bus)
    proc = start_ingest(bus, peer_udp)
    t_ns = fly_until_guided(peer_udp, watch, proc)  # AutopilotState is published all the same
    for seq in range(5):
        watch.command(seq, t_ns)
    peer_udp.flight(3)  # one more round through ingest after the commands
    assert watch.samples.wait(lambda: len(watch.samples.items) == 4, 20), proc.log()
    assert not watch.ingest_listens()  # nobody subscribes the command key
    assert peer_udp.datagrams == 0 and watch.acks.items == []
    wait_until(lambda: watch.counters().get("samples") == 4, 20, lambda: str(watch.counters()), watch=[proc])
    assert not any(name.startswith("commands_") for name in watch.counters())
    assert proc.stop() == 0
    assert peer_udp.datagrams == 0


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_a_command_before_any_autopilot_heartbeat_is_not_sent(bus: LocalBus, peer_udp: Peer) -> None:
    watch = Watch(bus, "uav1")
    proc = start_ingest(bus, peer_udp, "--accept-commands", "--vehicle", "uav1")
    wait_until(watch.ingest_listens, 20, "ingest never subscribed the --vehicle's command key", watch=[proc])
    watch.command(1, T0_US * 1000)  # nothing heard yet at all
    t_ns = peer_udp.flight(0)  # a scan and a fix, but no HEARTBEAT
    assert watch.samples.wait(lambda: len(watch.samples.items) == 1, 20), proc.log()
    watch.command(2, t_ns)
    assert watch.acks.wait(lambda: len(watch.acks.items) == 2, 20), proc.log()
    got = [(a.vehicle, a.seq, a.result, (a.detail or "").split(":")[0]) for _, a in watch.acks.items]
    assert got == [("uav1", 1, "not-sent", "no_autopilot"), ("uav1", 2, "not-sent", "no_autopilot")]
    assert watch.acks.items[1][1].t_ns == t_ns and watch.acks.items[0][1].t_ns == T0_US * 1000
    assert peer_udp.datagrams == 0
    wait_until(lambda: watch.counters().get("commands_refused_no_autopilot") == 2, 20, lambda: str(watch.counters()),
               watch=[proc])
    assert proc.stop() == 0


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_autopilot_state_follows_the_mode_and_a_command_outside_guided_is_not_sent(bus: LocalBus,
                                                                                  peer_udp: Peer) -> None:
    watch = Watch(bus)
    proc = start_ingest(bus, peer_udp, "--accept-commands")
    t_ns = fly_until_guided(peer_udp, watch, proc)
    wait_until(watch.ingest_listens, 20, "ingest never subscribed the command key", watch=[proc])
    peer_udp.heartbeat(RTL)  # the pilot takes it out of GUIDED
    assert watch.states.wait(lambda: watch.states.items[-1][1].mode == "RTL", 20), proc.log()
    modes = [(s.mode, s.guided, s.t_ns) for _, s in watch.states.items]
    assert modes[-1] == ("RTL", False, t_ns) and ("GUIDED", True, t_ns) in modes
    watch.command(1, t_ns)
    assert watch.acks.wait(lambda: len(watch.acks.items) == 1, 20), proc.log()
    ack = watch.acks.items[0][1]
    assert (ack.result, ack.code) == ("not-sent", None) and (ack.detail or "").startswith("not_guided")
    peer_udp.heartbeat(GUIDED)
    assert watch.states.wait(lambda: watch.states.items[-1][1].guided, 20)
    watch.command(2, t_ns)
    assert watch.acks.wait(lambda: len(watch.acks.items) == 2, 20), proc.log()
    assert watch.acks.items[1][1].result == "accepted"
    assert len(peer_udp.of("MISSION_ITEM_INT")) == 1  # only the command sent in GUIDED reached the link
    wait_until(lambda: watch.counters().get("mode_changes") == 2, 20, lambda: str(watch.counters()), watch=[proc])
    assert watch.counters()["commands_refused_not_guided"] == 1
    assert proc.stop() == 0


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_a_flood_of_commands_costs_no_received_rssi_frame(bus: LocalBus, peer_udp: Peer) -> None:
    n_scans, n_commands, window = 3000, 300, 400
    watch = Watch(bus)
    proc = start_ingest(bus, peer_udp, "--accept-commands")
    fly_until_guided(peer_udp, watch, proc, seconds=1)
    wait_until(watch.ingest_listens, 20, "ingest never subscribed the command key", watch=[proc])
    # the flight's one scan, counted before the flood: its sample may reach us after the GUIDED state did (two keys,
    # no order between them), and a base read too early counted it in the flood (3001 of 3000, once under load)
    base = 1
    assert watch.samples.wait(lambda: len(watch.samples.items) == base, 20), proc.log()
    for i in range(n_scans):  # 1000 scans per source second: however far the peer runs ahead of ingest (a window of
        # 400 scans), a command waiting for the previous one's answer stays within 5 s of the newest data
        t_ns = peer_udp.scan(10 + i, step_us=1_000)
        if i % 50 == 0:
            peer_udp.heartbeat(GUIDED)
        if i % 10 == 5:  # a command every 10 frames, stamped with the newest data as the planner does
            watch.command(i // 10, t_ns)
        if i % 200 == 199:
            assert watch.samples.wait(at_least(watch.samples, base + i + 1 - window), 30), \
                f"ingest fell behind at scan {i}\n{proc.log()}"
    assert watch.samples.wait(lambda: len(watch.samples.items) - base == n_scans, 30), \
        f"{len(watch.samples.items) - base} of {n_scans}\n{proc.log()}"
    assert watch.acks.wait(lambda: len(watch.acks.items) == n_commands, 30), \
        f"{len(watch.acks.items)} acks\n{proc.log()}"
    results = [a.result for _, a in watch.acks.items]
    assert set(results) <= {"accepted", "not-sent"}  # sent and answered, or superseded while one was outstanding
    assert sorted(a.seq for _, a in watch.acks.items) == list(range(n_commands))  # one ack per command, none lost
    sent = len(peer_udp.of("MISSION_ITEM_INT"))
    why = Counter((a.detail or "").split(":")[0] for _, a in watch.acks.items if a.result == "not-sent")
    # every refusal is a command superseded while the previous one was outstanding, or over the gate's rate: 300
    # commands in 3 s of source time, at most the burst of 5 and 2 per source second pass (issue 24)
    assert set(why) <= {"superseded", "rate"} and why["rate"] >= n_commands - 5 - 2 * 4, why
    assert sent == results.count("accepted") >= 2
    wait_until(lambda: watch.counters().get("commands_received") == n_commands and
               watch.counters().get("samples") == n_scans + 1, 20, lambda: str(watch.counters()), watch=[proc])
    counts = watch.counters()
    assert counts.get("link_rejected_garbage", 0) == 0 and counts["scans"] == n_scans + 1
    assert counts["commands_sent"] == sent and counts["commands_refused"] == n_commands - sent
    assert proc.stop() == 0
    print(f"flood: {n_scans} scans all received while {n_commands} commands came ({sent} sent, "
          f"{why['superseded']} superseded, {why['rate']} over the rate)")


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_signed_link_reposition_goes_signed_in_amsl_and_an_unsigned_heartbeat_changes_nothing(
        bus: LocalBus, stock: ModuleType, tmp_path: Path) -> None:
    key = hashlib.sha256(b"issue 15 signing").digest()
    key_file = tmp_path / "key"
    key_file.write_bytes(key)
    peer = Peer(stock, "udp", key=key)
    try:
        watch = Watch(bus)
        proc = start_ingest(bus, peer, "--accept-commands", "--goto-style", "reposition", "--signing-key",
                            str(key_file))
        t_ns = fly_until_guided(peer, watch, proc)
        wait_until(watch.ingest_listens, 20, "ingest never subscribed the command key", watch=[proc])
        forger = stock.MAVLink(None, srcSystem=1, srcComponent=1)  # the autopilot's ids, no key: claims RTL
        peer.send(forger, forger.heartbeat_encode(1, 3, 1 | 128, RTL, 4))
        peer.heartbeat(GUIDED)
        watch.command(3, t_ns, speed=18.0, radius=65.0)  # within a fixed wing's limits (the gate: issue 24)
        assert watch.acks.wait(lambda: len(watch.acks.items) == 1, 20), proc.log()
        ack = watch.acks.items[0][1]
        assert (ack.seq, ack.result, ack.command, ack.code) == (3, "accepted", "reposition", 0)
        (cmd,) = peer.of("COMMAND_INT")  # parsed by a parser that takes signed frames only
        assert cmd.get_signed()
        assert (cmd.target_system, cmd.target_component, cmd.frame, cmd.command) == \
            (1, 1, stock.MAV_FRAME_GLOBAL_INT, stock.MAV_CMD_DO_REPOSITION)
        assert (cmd.param1, cmd.param2, cmd.param3, cmd.param4) == (18.0, 0.0, 65.0, 0.0)  # a fixed wing: clockwise
        assert (cmd.x, cmd.y) == (408100000, 293650000)
        assert cmd.z == pytest.approx(HOME_AMSL_MM / 1000 + 45.0)  # above mean sea level: PX4 reads z so
        assert all(s.mode != "RTL" for _, s in watch.states.items)  # the forged heartbeat was not believed
        wait_until(lambda: watch.counters().get("link_rejected_unsigned", 0) >= 1, 20, lambda: str(watch.counters()),
                   watch=[proc])
        assert proc.stop() == 0
    finally:
        peer.close()


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_px4_in_hold_takes_a_reposition_and_out_of_hold_nothing(bus: LocalBus, peer_udp: Peer) -> None:
    hold, posctl = (3 << 24) | (4 << 16), 3 << 16  # PX4 custom_mode: sub << 24 | main << 16
    watch = Watch(bus)
    proc = start_ingest(bus, peer_udp, "--accept-commands", "--goto-style", "reposition")
    t_ns = 0
    for i in range(3):
        t_ns = peer_udp.flight(i)
    peer_udp.heartbeat(hold, autopilot=12, mav_type=2)  # a PX4 quadrotor in Hold
    assert watch.states.wait(lambda: any(s.guided for _, s in watch.states.items), 20), proc.log()
    assert watch.states.items[-1][1].mode == "LOITER"
    wait_until(watch.ingest_listens, 20, "ingest never subscribed the command key", watch=[proc])
    peer_udp.heartbeat(hold, autopilot=12, mav_type=2)
    watch.command(1, t_ns, speed=6.0, radius=0.0)
    assert watch.acks.wait(lambda: len(watch.acks.items) == 1, 20), proc.log()
    assert (watch.acks.items[0][1].result, watch.acks.items[0][1].command) == ("accepted", "reposition")
    (cmd,) = peer_udp.of("COMMAND_INT")
    assert (cmd.frame, cmd.command, cmd.param1, cmd.param2, cmd.param3) == (5, 192, 6.0, 0.0, 0.0)
    assert math.isnan(cmd.param4)  # a multirotor: yaw unchanged
    assert cmd.z == pytest.approx(HOME_AMSL_MM / 1000 + 45.0)
    peer_udp.heartbeat(posctl, autopilot=12, mav_type=2)  # the pilot takes over in Position mode
    assert watch.states.wait(lambda: watch.states.items[-1][1].mode == "POSCTL", 20), proc.log()
    watch.command(2, t_ns)
    assert watch.acks.wait(lambda: len(watch.acks.items) == 2, 20), proc.log()
    assert (watch.acks.items[1][1].result, (watch.acks.items[1][1].detail or "").split(":")[0]) == \
        ("not-sent", "not_guided")
    assert len(peer_udp.of("COMMAND_INT")) == 1
    assert proc.stop() == 0


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_a_hostile_publisher_gets_nothing_outside_the_envelope_sent_and_every_refusal_acked(
        bus: LocalBus, peer_udp: Peer) -> None:
    """Issue 24 item 1, the probe's rows: a session that is not the planner publishes, while the aircraft flies in
    GUIDED, targets 5 km outside the 4 km box and at the antipode, 20,000 m and -1,000 m above home, 1e30 m/s, 1e39
    (float32 overflow) speed and loiter radius, and a replay: none reaches the link, each gets its not-sent ack with
    the rule; the one command inside the envelope is sent and accepted."""
    watch = Watch(bus)
    proc = start_ingest(bus, peer_udp, "--accept-commands", "--command-burst", "20")  # the rate is its own test
    t_ns = fly_until_guided(peer_udp, watch, proc)
    wait_until(watch.ingest_listens, 20, "ingest never subscribed the command key", watch=[proc])
    peer_udp.heartbeat(GUIDED)
    lat, lon = 40.81, 29.365
    bad = [dict(lat=lat + 0.045), dict(lat=-lat, lon=lon - 180.0), dict(alt=20_000.0), dict(alt=-1000.0),
           dict(speed=1e30), dict(speed=1e39), dict(radius=1e39)]
    for seq, kw in enumerate(bad, start=1):
        watch.me.publish(keys.guidance_command("v1"), GuidanceCommand(
            t_ns, "v1", seq, kw.get("lat", lat), kw.get("lon", lon), kw.get("alt", 45.0), kw.get("radius", 70.0),
            kw.get("speed", 18.0), 0))
    assert watch.acks.wait(lambda: len(watch.acks.items) == len(bad), 20), proc.log()
    good = GuidanceCommand(t_ns, "v1", 8, lat, lon, 45.0, 70.0, 18.0, 0)
    watch.me.publish(keys.guidance_command("v1"), good)
    assert watch.acks.wait(lambda: len(watch.acks.items) == len(bad) + 1, 20), proc.log()
    watch.me.publish(keys.guidance_command("v1"), good)  # the same command again: a replay
    assert watch.acks.wait(lambda: len(watch.acks.items) == len(bad) + 2, 20), proc.log()
    got = [(a.seq, a.result, (a.detail or "").split(":")[0]) for _, a in watch.acks.items]
    assert got == [(1, "not-sent", "outside_fence"), (2, "not-sent", "outside_fence"), (3, "not-sent", "altitude"),
                   (4, "not-sent", "altitude"), (5, "not-sent", "speed"), (6, "not-sent", "not_finite"),
                   (7, "not-sent", "not_finite"), (8, "accepted", ""), (8, "not-sent", "replay")], got
    (item,) = peer_udp.of("MISSION_ITEM_INT")  # only the one inside the envelope reached the autopilot
    assert (item.x, item.y, item.z) == (408100000, 293650000, 45.0)
    assert len(peer_udp.of("COMMAND_LONG")) == 1  # its DO_CHANGE_SPEED; none of the refused ones'
    wait_until(lambda: watch.counters().get("commands_refused") == 8, 20, lambda: str(watch.counters()),
               watch=[proc])
    assert proc.stop() == 0


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_with_a_command_key_only_signed_commands_reach_the_autopilot(bus: LocalBus, peer_udp: Peer,
                                                                     tmp_path: Path) -> None:
    """Issue 24 item 2: ingest with --command-key refuses a stray session's unsigned command, a second planner's
    with another key and a tampered one, each with its ack; the planner's signed command is sent and accepted."""
    key = hashlib.sha256(b"issue 24 command key").digest()
    key_file = tmp_path / "command.key"
    key_file.write_text(key.hex())  # 64 hex digits: signing_key.py's convention
    watch = Watch(bus)
    proc = start_ingest(bus, peer_udp, "--accept-commands", "--command-key", str(key_file))
    t_ns = fly_until_guided(peer_udp, watch, proc)
    wait_until(watch.ingest_listens, 20, "ingest never subscribed the command key", watch=[proc])
    peer_udp.heartbeat(GUIDED)

    def command(seq: int) -> GuidanceCommand:
        return GuidanceCommand(t_ns, "v1", seq, 40.81, 29.365, 45.0, 70.0, None, 0, "planner-1")

    stray = command(1)
    other = command_auth.sign(command(2), hashlib.sha256(b"another key").digest())
    tampered = msgspec.structs.replace(command_auth.sign(command(3), key), rel_alt_m=20_000.0)
    for c in (stray, other, tampered):
        watch.me.publish(keys.guidance_command("v1"), c)
    assert watch.acks.wait(lambda: len(watch.acks.items) == 3, 20), proc.log()
    watch.me.publish(keys.guidance_command("v1"), command_auth.sign(command(4), key))
    assert watch.acks.wait(lambda: len(watch.acks.items) == 4, 20), proc.log()
    got = [(a.seq, a.result, (a.detail or "").split(":")[0]) for _, a in watch.acks.items]
    assert got == [(1, "not-sent", "unsigned"), (2, "not-sent", "bad_auth"), (3, "not-sent", "bad_auth"),
                   (4, "accepted", "")], got
    assert len(peer_udp.of("MISSION_ITEM_INT")) == 1
    wait_until(lambda: watch.counters().get("commands_refused_bad_auth") == 2, 20, lambda: str(watch.counters()),
               watch=[proc])
    assert proc.stop() == 0


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_accept_commands_without_a_key_or_a_fence_exits_2_naming_the_flag(bus: LocalBus, peer_udp: Peer) -> None:
    """Issue 24 items 1 and 2: the contract changed on purpose; the process exits 2 before it opens anything."""
    for i, (flags, says) in enumerate(((["--accept-commands"], "--accept-commands needs --fence"),
                        (["--accept-commands", *envelope_flags(write_box(bus.log_dir / "f.geojson", 40.8, 29.36,
                                                                          500.0))],
                         "--accept-commands needs --command-key FILE"))):
        proc = bus.start(f"ingest-{i}", "rssiloc.services.ingest", "--mavlink", peer_udp.conn_spec, *flags)
        assert proc.wait(30) == 2, proc.log()
        assert says in proc.log(), proc.log()
    assert peer_udp.datagrams == 0


class Stranger:
    """Another UDP socket on this host that sends the autopilot's own HEARTBEAT (system 1, component 1) to ingest,
    and keeps whatever ingest sends it."""

    def __init__(self, stock: ModuleType, ingest_port: int, key: bytes | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = stock.MAVLink(None, srcSystem=1, srcComponent=1)
        if key is not None:
            self.mav.signing.secret_key, self.mav.signing.sign_outgoing, self.mav.signing.link_id = key, True, 5
            self.mav.signing.timestamp = int((time.time() - 1_420_070_400) * 100_000) + 10**6
        self.to = ("127.0.0.1", ingest_port)

    def heartbeat(self, custom_mode: int) -> None:
        self.sock.sendto(bytes(self.mav.heartbeat_encode(1, 3, 1 | 128, custom_mode, 4).pack(self.mav)), self.to)
        self.mav.seq = (self.mav.seq + 1) % 256

    def received(self) -> list[bytes]:
        out = []
        while True:
            try:
                out.append(self.sock.recv(65535))
            except BlockingIOError:
                return out

    def close(self) -> None:
        self.sock.close()


LOITER = 12  # ArduPlane custom_mode


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_a_strangers_heartbeat_neither_takes_the_commands_nor_sets_the_mode(bus: LocalBus, stock: ModuleType,
                                                                            peer_udp: Peer) -> None:
    """Issue 24 item 3, the probe's rows on an unsigned link: a stranger sending the autopilot's own HEARTBEAT from
    another UDP port got the next MISSION_ITEM_INT, and a forged GUIDED after the pilot's switch to LOITER let a
    command through. Now the commands go to where the autopilot was first heard, and the stranger's heartbeats count
    for nothing."""
    stranger = Stranger(stock, peer_udp.port)
    try:
        watch = Watch(bus)
        proc = start_ingest(bus, peer_udp, "--accept-commands")
        t_ns = fly_until_guided(peer_udp, watch, proc)
        wait_until(watch.ingest_listens, 20, "ingest never subscribed the command key", watch=[proc])
        stranger.heartbeat(GUIDED)  # the autopilot's ids, from another port
        peer_udp.flight(3)
        wait_until(lambda: watch.counters().get("link_rejected_autopilot_address", 0) >= 1, 20,
                   lambda: str(watch.counters()), watch=[proc])
        watch.command(1, t_ns)
        assert watch.acks.wait(lambda: len(watch.acks.items) == 1, 20), proc.log()
        assert watch.acks.items[0][1].result == "accepted"
        assert len(peer_udp.of("MISSION_ITEM_INT")) == 1  # to the autopilot
        peer_udp.heartbeat(LOITER)  # the pilot takes it back
        assert watch.states.wait(lambda: watch.states.items[-1][1].mode == "LOITER", 20), proc.log()
        stranger.heartbeat(GUIDED)  # a forged GUIDED right after
        peer_udp.flight(4)
        wait_until(lambda: watch.counters().get("link_rejected_autopilot_address", 0) >= 2, 20,
                   lambda: str(watch.counters()), watch=[proc])
        watch.command(2, t_ns + 4 * 1_000_000_000)
        assert watch.acks.wait(lambda: len(watch.acks.items) == 2, 20), proc.log()
        assert (watch.acks.items[1][1].detail or "").startswith("not_guided")
        assert watch.states.items[-1][1].mode == "LOITER"  # the forged GUIDED was never published either
        assert stranger.received() == [] and len(peer_udp.of("MISSION_ITEM_INT")) == 1
        assert proc.stop() == 0
    finally:
        stranger.close()


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_a_given_autopilot_address_holds_from_the_first_heartbeat(bus: LocalBus, stock: ModuleType,
                                                                  peer_udp: Peer) -> None:
    """--autopilot-address: a stranger heard before the autopilot does not take the pin."""
    stranger = Stranger(stock, peer_udp.port)
    try:
        watch = Watch(bus)
        host, port = peer_udp.sock.getsockname()
        proc = start_ingest(bus, peer_udp, "--accept-commands", "--autopilot-address", f"{host}:{port}")
        stranger.heartbeat(GUIDED)  # first
        t_ns = fly_until_guided(peer_udp, watch, proc)
        wait_until(watch.ingest_listens, 20, "ingest never subscribed the command key", watch=[proc])
        peer_udp.heartbeat(GUIDED)
        watch.command(1, t_ns)
        assert watch.acks.wait(lambda: len(watch.acks.items) == 1, 20), proc.log()
        assert watch.acks.items[0][1].result == "accepted" and len(peer_udp.of("MISSION_ITEM_INT")) == 1
        assert stranger.received() == []
        wait_until(lambda: watch.counters().get("link_rejected_autopilot_address", 0) >= 1, 20,
                   lambda: str(watch.counters()), watch=[proc])
        assert proc.stop() == 0
    finally:
        stranger.close()


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_on_a_signed_link_a_signed_heartbeat_moves_the_address_and_an_unsigned_one_counts_for_nothing(
        bus: LocalBus, stock: ModuleType, tmp_path: Path) -> None:
    """Issue 24 item 3: with MAVLink signing on, only signed heartbeats count for mode, and the autopilot that moves
    to another port (a restarted link, a new route) takes its commands with it when its heartbeat is signed."""
    key = hashlib.sha256(b"issue 24 pinning").digest()
    key_file = tmp_path / "key"
    key_file.write_bytes(key)
    peer = Peer(stock, "udp", key=key)
    moved = Stranger(stock, peer.port, key=key)  # the genuine autopilot, signing, from a new port
    forger = Stranger(stock, peer.port)  # the same ids, no key
    try:
        watch = Watch(bus)
        proc = start_ingest(bus, peer, "--accept-commands", "--signing-key", str(key_file))
        t_ns = fly_until_guided(peer, watch, proc)
        wait_until(watch.ingest_listens, 20, "ingest never subscribed the command key", watch=[proc])
        forger.heartbeat(GUIDED)
        wait_until(lambda: watch.counters().get("link_rejected_unsigned", 0) >= 1, 20,
                   lambda: str(watch.counters()), watch=[proc])
        moved.heartbeat(GUIDED)
        wait_until(lambda: watch.counters().get("link_autopilot_moves", 0) == 1, 20,
                   lambda: str(watch.counters()), watch=[proc])
        watch.command(1, t_ns)
        got: list[bytes] = []
        parser = stock.MAVLink(None)
        parser.signing.secret_key = key  # takes signed frames only

        def arrived() -> bool:
            got.extend(moved.received())
            return any(m.get_type() == "MISSION_ITEM_INT" for d in got for m in (parser.parse_buffer(d) or []))

        wait_until(arrived, 20, "the signed go-to never reached the moved autopilot", watch=[proc])
        assert forger.received() == [] and peer.of("MISSION_ITEM_INT") == []  # only the new address got it
        assert proc.stop() == 0
    finally:
        moved.close()
        forger.close()
        peer.close()

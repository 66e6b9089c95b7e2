"""Issue 15 item 3: the command thread. A link whose writer blocks never holds the reader's calls; a timeout fires
with no frame coming; frames sent with a signing key verify with it."""

from __future__ import annotations

import hashlib
import logging
import threading
import time
from typing import Any

import pytest

from rssiloc.schemas import keys
from rssiloc.schemas.messages import AutopilotState, GuidanceAck, GuidanceCommand
from rssiloc.services.ingest.commander import Commander
from rssiloc.services.ingest.commands import CommandBook
from rssiloc.services.ingest.framing import Framer
from rssiloc.services.ingest.signing import SignatureChecker
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from tests.harness import wait_until

MOD = mavlink_dialect.load()
T0_NS = 1_700_000_000_000_000_000
KEY = hashlib.sha256(b"commander test").digest()


class Sub:
    """A subscription of FakeBus: undeclare removes its key."""

    def __init__(self, bus: FakeBus, key: str) -> None:
        self.bus, self.key = bus, key

    def undeclare(self) -> None:
        self.bus.subscribed.remove(self.key)


class FakeBus:
    """What the commander uses of a Bus: publish, subscribe, counters."""

    def __init__(self) -> None:
        self.counters = Counters(logging.getLogger("test"))
        self.cond = threading.Condition()
        self.acks: list[GuidanceAck] = []
        self.subscribed: list[str] = []

    def publish(self, key: str, msg: Any) -> None:
        assert key == keys.guidance_ack(msg.vehicle)
        with self.cond:
            self.acks.append(msg)
            self.cond.notify_all()

    def subscribe(self, key: str, _cls: type, _callback: Any) -> Sub:
        self.subscribed.append(key)
        return Sub(self, key)

    def wait(self, n: int, timeout: float) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: len(self.acks) >= n, timeout)


class Link:
    """A writer that blocks until released (a stalled serial port or TCP peer), keeping what it wrote."""

    def __init__(self, block: bool) -> None:
        self.release = threading.Event()
        if not block:
            self.release.set()
        self.frames: list[bytes] = []

    def write(self, data: bytes, _address: Any) -> None:
        self.release.wait(10)
        self.frames.append(data)


def state() -> AutopilotState:
    return AutopilotState(T0_NS, "v1", 3, 1, 129, 15, "GUIDED", True, True)


def command(seq: int) -> GuidanceCommand:
    return GuidanceCommand(T0_NS, "v1", seq, 40.8, 29.36, 40.0, 60.0, None, 0)


def make(link: Link, timeout_s: float = 3.0, key: bytes | None = None) -> tuple[Commander, FakeBus]:
    bus = FakeBus()
    clock = {"v1": (T0_NS, 400.0)}.get
    c = Commander(bus, link.write, clock, CommandBook(ack_timeout_s=timeout_s), (255, 190), key)  # type: ignore[arg-type]
    c.start()
    return c, bus


@pytest.mark.timeout(30)
def test_a_blocked_writer_never_holds_the_reader_or_zenoh_threads() -> None:
    link = Link(block=True)
    c, bus = make(link)
    try:
        c.heard_autopilot("v1", 1, 1, None, state())
        c.on_command("k", command(1))  # the thread now sits in the blocked write
        t0 = time.perf_counter()
        for i in range(2000):  # what the reader loop and Zenoh's threads call, while the link is stuck
            c.heard_autopilot("v1", 1, 1, None, state())
            c.heard_answer(1, 1, MOD.MAVLink_mission_ack_message(255, 190, 0, 0))
            c.on_command("k", command(2 + i))
        per_call_ms = (time.perf_counter() - t0) / 6000 * 1e3
        print(f"reader-side call while the link is stuck: {per_call_ms * 1e3:.1f} us")
        assert per_call_ms < 1.0, per_call_ms  # queue appends (measured 5.5 us); the write is stuck for seconds
        assert link.frames == []
        link.release.set()
        assert bus.wait(1, 10)  # once the link moves, the queued answers end the command
        assert bus.acks[0].seq == 1 and bus.acks[0].result == "accepted"
    finally:
        link.release.set()
        c.stop()
    assert bus.subscribed == [keys.guidance_command("v1")]


@pytest.mark.timeout(30)
def test_the_timeout_fires_with_no_frame_at_all() -> None:
    link = Link(block=False)
    c, bus = make(link, timeout_s=0.3)
    try:
        c.heard_autopilot("v1", 1, 1, None, state())
        t0 = time.monotonic()
        c.on_command("k", command(7))
        assert bus.wait(1, 5)
        waited = time.monotonic() - t0
        assert (bus.acks[0].seq, bus.acks[0].result) == (7, "timeout")
        assert waited >= 0.25, waited  # not before its 0.3 s (bus.wait bounds it from above)
        assert c.counters("v1")["commands_timeout"] == 1
    finally:
        c.stop()


@pytest.mark.timeout(30)
def test_sent_frames_are_signed_with_the_key() -> None:
    link = Link(block=False)
    c, _bus = make(link, key=KEY)
    try:
        c.heard_autopilot("v1", 1, 1, None, state())
        c.on_command("k", GuidanceCommand(T0_NS, "v1", 1, 40.8, 29.36, 40.0, 60.0, 12.0, 0))  # speed + go-to
        wait_until(lambda: len(link.frames) >= 2, 5, "the writer never sent both frames")  # a plain list it fills
    finally:
        c.stop()
    assert len(link.frames) == 2
    checker = SignatureChecker(KEY)
    crc_extra = {msgid: cls.crc_extra for msgid, cls in MOD.mavlink_map.items()}
    framer = Framer(crc_extra, lambda b: int(MOD.x25crc(b).crc), lambda r, d: pytest.fail(f"{r}: {d}"))
    frames = [f for data in link.frames for f in framer.unit(data)]
    assert [f.msgid for f in frames] == [76, 73]  # COMMAND_LONG (DO_CHANGE_SPEED), MISSION_ITEM_INT
    assert all(f.signed and (f.sysid, f.compid) == (255, 190) for f in frames)
    assert [checker.check(f.data, f.sysid, f.compid) for f in frames] == [None, None]
    assert SignatureChecker(hashlib.sha256(b"another key").digest()).check(frames[0].data, 255, 190) == \
        "bad_signature"


@pytest.mark.timeout(30)
def test_a_value_that_cannot_be_packed_sends_nothing_and_is_acked() -> None:
    """Issue 24 item 1: speed or loiter radius 1e39 overflowed float32 in the packing: no frame and no ack. Even with
    no gate in front (ingest's gate refuses it first, `not_finite`), it ends in a not-sent ack, and nothing is sent."""
    link = Link(block=False)
    c, bus = make(link)
    try:
        c.heard_autopilot("v1", 1, 1, None, state())
        c.on_command("k", GuidanceCommand(T0_NS, "v1", 1, 40.8, 29.36, 40.0, 60.0, 1e39, 0))
        c.on_command("k", GuidanceCommand(T0_NS, "v1", 2, 40.8, 29.36, 40.0, 1e39, None, 0))
        assert bus.wait(2, 5)
    finally:
        c.stop()
    assert [(a.seq, a.result, (a.detail or "").split(":")[0]) for a in bus.acks] == \
        [(1, "not-sent", "unpackable"), (2, "not-sent", "unpackable")]
    assert link.frames == []  # not even the DO_CHANGE_SPEED that came before the go-to
    assert c.counters("v1")["commands_refused_unpackable"] == 2 and c.counters("v1")["commands_sent"] == 0


@pytest.mark.timeout(30)
def test_a_vehicle_heard_after_a_full_table_is_still_served() -> None:
    """Issue 24 item 5: 64 strangers' ids fill the table (one frame each); the real vehicle's heartbeat then evicts
    the one idle longest and its commands are subscribed."""
    from rssiloc.services.ingest.commands import MAX_VEHICLES

    c, bus = make(Link(block=False))
    try:
        c.watch([f"v{k}" for k in range(100, 100 + MAX_VEHICLES)])
        wait_until(lambda: len(bus.subscribed) == MAX_VEHICLES, 10, "the strangers' subscriptions")
        c.heard_autopilot("v1", 1, 1, ("127.0.0.1", 14550), state())
        wait_until(lambda: keys.guidance_command("v1") in bus.subscribed, 10, "the real vehicle not subscribed")
        assert len(bus.subscribed) == MAX_VEHICLES and keys.guidance_command("v100") not in bus.subscribed
        assert bus.counters.snapshot().get("evicted_command_vehicles") == 1
    finally:
        c.stop()

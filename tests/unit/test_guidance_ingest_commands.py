"""Issue 15 item 3: which commands ingest sends and which it refuses, the exact frames (decoded by a stock-pymavlink
dialect built from the XML), how each command ends (ack, rejection, timeout), and a fuzz of the answer path."""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rssiloc.schemas.messages import AutopilotState, GuidanceAck, GuidanceCommand
from rssiloc.schemas.validation import encode
from rssiloc.services.ingest import goto
from rssiloc.services.ingest.commands import CommandBook, Publish, Send
from rssiloc.services.ingest.gate import Envelope, Gate
from rssiloc.services.runtime.geo.fence import parse_fence
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from tests.stock_mavlink import build_stock_dialect
from tests.support.fences import box

MOD = mavlink_dialect.load()
T0_NS = 1_700_000_000_000_000_000
HOME_AMSL = 412.5
S = 1_000_000_000


# one worker for this module under make test's --dist loadgroup: otherwise each worker that ran one of its tests
# built the module-scoped stock dialect (mavgen) again
pytestmark = pytest.mark.xdist_group("guidance-ingest-commands")


@pytest.fixture(scope="module")
def stock(tmp_path_factory: pytest.TempPathFactory) -> ModuleType:
    return build_stock_dialect(tmp_path_factory.mktemp("stock"))


def state(guided: bool = True, vehicle_type: int = 1, ap: int = 3, mode: str = "GUIDED") -> AutopilotState:
    return AutopilotState(T0_NS, "v1", ap, vehicle_type, 129, 15 if guided else 11, mode if guided else "RTL",
                          guided, True)


def command(seq: int = 1, t_ns: int = T0_NS, speed: float | None = None, radius: float = 60.0) -> GuidanceCommand:
    return GuidanceCommand(t_ns, "v1", seq, 40.8075681, 29.3642849, 40.0, radius, speed, 0)


class Clock:
    def __init__(self, newest: int | None = T0_NS, home: float | None = HOME_AMSL) -> None:
        self.newest, self.home = newest, home

    def __call__(self, vid: str) -> tuple[int, float | None] | None:
        return None if self.newest is None or vid != "v1" else (self.newest, self.home)


def book(style: str = goto.MISSION_ITEM, guided: bool = True, vehicle_type: int = 1) -> CommandBook:
    b = CommandBook(style, (255, 190), 3.0, 5.0, MOD)
    b.autopilot("v1", 1, 1, ("127.0.0.1", 14551), state(guided, vehicle_type), now=100.0)
    return b


def wire(stock: ModuleType, send: Send) -> list[Any]:
    """The frames of `send` packed by the project and parsed by the stock dialect, as a peer would see them."""
    mav = MOD.MAVLink(None, srcSystem=255, srcComponent=190)
    peer = stock.MAVLink(None)
    out = []
    for m in send.messages:
        got = peer.parse_buffer(bytes(m.pack(mav)))
        assert got is not None and len(got) == 1
        out.append(got[0])
    return out


def acks(actions: list[Any]) -> list[GuidanceAck]:
    return [a.ack for a in actions if isinstance(a, Publish)]


def sends(actions: list[Any]) -> list[Send]:
    return [a for a in actions if isinstance(a, Send)]


def mission_ack(code: int = 0, target: tuple[int, int] = (255, 190), mission_type: int = 0) -> Any:
    return MOD.MAVLink_mission_ack_message(target[0], target[1], code, mission_type)


def command_ack(cmd: int, result: int, target: tuple[int, int] = (255, 190)) -> Any:
    return MOD.MAVLink_command_ack_message(cmd, result, 0, 0, target[0], target[1])


def test_mission_item_frame_fields_as_arduplane_reads_them(stock: ModuleType) -> None:
    b = book()
    (send,) = sends(b.command(command(), 100.5, Clock()))
    assert send.address == ("127.0.0.1", 14551)
    (m,) = wire(stock, send)
    assert m.get_type() == "MISSION_ITEM_INT"
    assert (m.target_system, m.target_component, m.seq, m.frame, m.command, m.current, m.autocontinue) == \
        (1, 1, 0, stock.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, stock.MAV_CMD_NAV_WAYPOINT, 2, 0)
    assert (m.x, m.y, m.z, m.mission_type) == (408075681, 293642849, 40.0, stock.MAV_MISSION_TYPE_MISSION)
    assert (m.param1, m.param2, m.param3) == (0.0, 0.0, 60.0) and math.isnan(m.param4)
    assert b.counters("v1")["commands_sent"] == 1


@pytest.mark.parametrize(("vehicle_type", "speed_type"), [(1, 0), (2, 1)])
def test_a_speed_goes_first_as_do_change_speed(stock: ModuleType, vehicle_type: int, speed_type: int) -> None:
    b = book(vehicle_type=vehicle_type)
    (send,) = sends(b.command(command(speed=14.0), 100.5, Clock()))
    speed, item = wire(stock, send)
    assert speed.get_type() == "COMMAND_LONG" and item.get_type() == "MISSION_ITEM_INT"
    assert (speed.target_system, speed.target_component, speed.command, speed.confirmation) == \
        (1, 1, stock.MAV_CMD_DO_CHANGE_SPEED, 0)
    assert (speed.param1, speed.param2, speed.param3) == (speed_type, 14.0, -1.0)
    # its COMMAND_ACK is counted and told in the go-to's ack; the go-to's MISSION_ACK ends the command
    assert b.answer(1, 1, command_ack(178, 0), 100.6, Clock()) == []
    (ack,) = acks(b.answer(1, 1, mission_ack(0), 100.7, Clock()))
    assert (ack.result, ack.command, ack.code) == ("accepted", "mission-item", 0)
    assert "speed accepted" in (ack.detail or "")
    assert b.counters("v1")["speed_acked"] == 1 and b.counters("v1")["commands_acked"] == 1


@pytest.mark.parametrize(("vehicle_type", "yaw_nan"), [(1, False), (2, True)])
def test_reposition_frame_fields_altitude_above_mean_sea_level(stock: ModuleType, vehicle_type: int,
                                                               yaw_nan: bool) -> None:
    b = book(goto.REPOSITION, vehicle_type=vehicle_type)
    (send,) = sends(b.command(command(speed=8.0, radius=45.0), 100.5, Clock()))
    (m,) = wire(stock, send)
    assert m.get_type() == "COMMAND_INT"
    assert (m.target_system, m.target_component, m.frame, m.command) == \
        (1, 1, stock.MAV_FRAME_GLOBAL_INT, stock.MAV_CMD_DO_REPOSITION)
    assert (m.param1, m.param2, m.param3) == (8.0, 0.0, 45.0)  # param2 0: never the change-mode flag
    assert math.isnan(m.param4) if yaw_nan else m.param4 == 0.0
    assert (m.x, m.y) == (408075681, 293642849) and m.z == pytest.approx(HOME_AMSL + 40.0)
    (ack,) = acks(b.answer(1, 1, command_ack(192, 5), 100.6, Clock()) +  # IN_PROGRESS waits on
                  b.answer(1, 1, command_ack(192, 4), 100.7, Clock()))
    assert (ack.result, ack.command, ack.code) == ("rejected", "reposition", 4)


def test_refusals_are_acked_not_sent_and_counted() -> None:
    cases = [  # (book, command, clock, now) -> reason
        (CommandBook(mod=MOD), command(), Clock(), 100.5, "no_autopilot"),
        (book(guided=False), command(), Clock(), 100.5, "not_guided"),
        (book(), command(), Clock(), 106.0, "autopilot_silent"),
        (book(), command(), Clock(newest=None), 100.5, "no_clock"),
        (book(), command(t_ns=T0_NS - 6 * S), Clock(), 100.5, "stale"),
        (book(), command(t_ns=T0_NS + 31 * S), Clock(), 100.5, "ahead"),
        (book(goto.REPOSITION), command(), Clock(home=None), 100.5, "no_home"),
    ]
    for b, cmd, clock, now, reason in cases:
        actions = b.command(cmd, now, clock)
        (ack,) = acks(actions)
        assert sends(actions) == []
        assert ack.result == "not-sent" and (ack.detail or "").startswith(reason), (reason, ack.detail)
        assert ack.t_ns == (clock.newest if clock.newest is not None else cmd.t_ns)
        encode(ack)
        counts = b.counters("v1")
        assert counts["commands_refused"] == 1 and counts[f"commands_refused_{reason}"] == 1
    # 4.9 s old and 29 s ahead still go
    assert sends(book().command(command(t_ns=T0_NS - 49 * S // 10), 100.5, Clock()))
    assert sends(book().command(command(t_ns=T0_NS + 29 * S), 100.5, Clock()))


def test_one_outstanding_command_a_newer_one_waits_and_supersedes_the_waiting_one() -> None:
    b = book()
    assert len(sends(b.command(command(1), 100.1, Clock()))) == 1
    assert b.command(command(2), 100.2, Clock()) == []  # waits: MISSION_ACK could not tell 1 from 2
    (superseded,) = acks(b.command(command(3), 100.3, Clock()))
    assert (superseded.seq, superseded.result) == (2, "not-sent") and "superseded" in (superseded.detail or "")
    done = b.answer(1, 1, mission_ack(0), 100.4, Clock())
    assert [(a.seq, a.result) for a in acks(done)] == [(1, "accepted")]
    assert [s.seq for s in sends(done)] == [3]  # the waiting one goes once the first is answered
    (err,) = acks(b.answer(1, 1, mission_ack(1), 100.5, Clock()))  # MAV_MISSION_ERROR: not in GUIDED
    assert (err.seq, err.result, err.code) == (3, "rejected", 1)
    counts = b.counters("v1")
    assert (counts["commands_received"], counts["commands_sent"], counts["commands_acked"],
            counts["commands_rejected"], counts["commands_refused_superseded"]) == (3, 2, 1, 1, 1)


def test_answers_from_others_or_to_others_do_not_end_a_command() -> None:
    b = book()
    b.command(command(1), 100.1, Clock())
    assert b.answer(2, 1, mission_ack(0), 100.2, Clock()) == []  # another system
    assert b.answer(1, 191, mission_ack(0), 100.2, Clock()) == []  # another component of the system
    assert b.answer(1, 1, mission_ack(0, target=(255, 191)), 100.2, Clock()) == []  # another GCS's answer
    assert b.answer(1, 1, mission_ack(0, mission_type=1), 100.2, Clock()) == []  # a fence upload's answer
    assert b.answer(1, 1, command_ack(192, 0), 100.2, Clock()) == []  # not what was sent
    assert b.outstanding() == ["v1"]
    assert acks(b.answer(1, 1, mission_ack(0, target=(0, 0)), 100.3, Clock()))[0].result == "accepted"
    assert b.counters("v1")["acks_not_ours"] == 1 and b.shared["acks_unmatched"] == 2


def test_timeout_fires_at_the_deadline_and_a_failed_write_is_not_sent() -> None:
    b = book()
    b.command(command(1), 100.0, Clock())
    assert b.next_deadline() == 103.0
    assert b.expire(102.9, Clock()) == []
    (ack,) = acks(b.expire(103.0, Clock()))
    assert (ack.seq, ack.result, ack.code) == (1, "timeout", None)
    assert b.answer(1, 1, mission_ack(0), 103.1, Clock()) == []  # too late: counted, never a second ack
    b.autopilot("v1", 1, 1, None, state(), now=104.0)
    b.command(command(2), 104.0, Clock())
    (failed,) = acks(b.send_failed("v1", 2, "the peer took no bytes for 1 s", 104.1, Clock()))
    assert (failed.seq, failed.result) == (2, "not-sent") and (failed.detail or "").startswith("link_error")
    counts = b.counters("v1")
    assert (counts["commands_sent"], counts["commands_timeout"], counts["commands_refused"]) == (1, 1, 1)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["MISSION_ACK", "COMMAND_ACK"]), st.integers(0, 255), st.integers(0, 255),
                          st.integers(0, 65535), st.integers(0, 255), st.integers(0, 255), st.integers(0, 255)),
                max_size=12), st.sampled_from(goto.STYLES))
def test_any_answers_never_raise_and_end_a_command_at_most_once(answers: list[tuple[Any, ...]], style: str) -> None:
    b = book(style)
    b.command(command(1), 100.0, Clock())
    ended: list[GuidanceAck] = []
    for kind, sysid, compid, code, result, tsys, tcomp in answers:
        msg = (MOD.MAVLink_mission_ack_message(tsys, tcomp, result, code % 256) if kind == "MISSION_ACK" else
               MOD.MAVLink_command_ack_message(code, result, 0, 0, tsys, tcomp))
        ended += acks(b.answer(sysid, compid, msg, 100.5, Clock()))
    ended += acks(b.expire(104.0, Clock()))
    assert len(ended) == 1 and ended[0].seq == 1
    assert ended[0].result in ("accepted", "rejected", "timeout")
    encode(ended[0])


def test_with_a_gate_every_refusal_of_the_envelope_is_acked_and_nothing_is_sent() -> None:
    """Issue 24 item 1: the book asks the gate on receipt and again before sending; each refusal is a not-sent ack."""
    lat, lon = 40.8075681, 29.3642849
    gate = Gate(Envelope(parse_fence(box(lat, lon, 500.0)), 20.0, 100.0))
    b = CommandBook(goto.MISSION_ITEM, (255, 190), 3.0, 5.0, MOD, gate=gate, fix_of={"v1": (T0_NS, lat, lon)}.get)
    b.autopilot("v1", 1, 1, None, state(), now=100.0)
    far = GuidanceCommand(T0_NS, "v1", 1, lat + 0.05, lon, 40.0, 60.0, 18.0, 0)
    overflow = GuidanceCommand(T0_NS, "v1", 2, lat, lon, 40.0, 60.0, 1e39, 0)
    high = GuidanceCommand(T0_NS, "v1", 3, lat, lon, 20_000.0, 60.0, 18.0, 0)
    got = [acks(b.command(c, 100.5, Clock())) for c in (far, overflow, high)]
    assert [(a.seq, a.result, (a.detail or "").split(":")[0]) for (a,) in got] == \
        [(1, "not-sent", "outside_fence"), (2, "not-sent", "not_finite"), (3, "not-sent", "altitude")]
    replay = acks(b.command(high, 100.6, Clock()))
    assert (replay[0].detail or "").startswith("replay")
    ok = b.command(GuidanceCommand(T0_NS, "v1", 4, lat + 0.001, lon, 40.0, 60.0, 18.0, 0), 100.7, Clock())
    assert len(sends(ok)) == 1 and b.counters("v1")["commands_refused"] == 4

"""The simulated autopilot's ear (autopilot_link.py): what ArduPilot answers to guided go-tos and mode changes,
frames built by a stock pymavlink (from the XML, not the project's module); fuzzed bytes and fields never raise."""

from __future__ import annotations

import math
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from rssiloc.services.simulator.autopilot_link import AutopilotLink
from rssiloc.services.simulator.live import LiveFlight
from rssiloc.services.simulator.plan import Guided
from tests.stock_mavlink import build_stock_dialect

# one worker for this module under make test's --dist loadgroup: otherwise each worker that ran one of its tests
# built the module-scoped stock dialect (mavgen) again
pytestmark = pytest.mark.xdist_group("guided-sim-autopilot-link")


@pytest.fixture(scope="module")
def stock(tmp_path_factory: pytest.TempPathFactory) -> ModuleType:
    return build_stock_dialect(Path(tmp_path_factory.mktemp("stock")), "stock_ear")


def ear_for(airframe: str, guided: bool) -> AutopilotLink:
    lf = LiveFlight("afar", 1, airframe=airframe, guided_after_s=30.0 if guided else None, duration_s=120.0)
    for _ in range(320):
        lf.step()
    return AutopilotLink(lf, mavlink_dialect.load())


def frame(mod: ModuleType, msg: Any) -> bytes:
    enc = mod.MAVLink(None, 255, 190)
    enc.WIRE_PROTOCOL_VERSION = "2.0"
    return bytes(msg.pack(enc))


def item(mod: ModuleType, ear: AutopilotLink, *, frame_: int | None = None, command: int | None = None,
         current: int = 2, x: int | None = None, z: float = 50.0, radius: float = 0.0) -> Any:
    lat, lon = ear.flight.frame.to_geodetic([60.0], [120.0])
    return mod.MAVLink_mission_item_int_message(
        1, 1, 0, mod.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT if frame_ is None else frame_,
        mod.MAV_CMD_NAV_WAYPOINT if command is None else command, current, 0, 0.0, 0.0, radius, math.nan,
        round(float(lat[0]) * 1e7) if x is None else x, round(float(lon[0]) * 1e7), z, 0)


def one(replies: list[Any]) -> Any:
    assert len(replies) == 1, replies
    return replies[0]


@pytest.mark.timeout(60)
def test_mission_item_current_2_is_accepted_in_guided_and_flown(stock: ModuleType) -> None:
    ear = ear_for("multirotor", guided=True)
    ack = one(ear.receive(frame(stock, item(stock, ear))))
    assert ack.get_type() == "MISSION_ACK" and ack.type == stock.MAV_MISSION_ACCEPTED
    assert (ack.target_system, ack.target_component) == (255, 190)  # addressed back to the sender
    target = ear.flight._flight.override
    assert isinstance(target, Guided)
    assert abs(target.x - 60.0) < 0.5 and abs(target.y - 120.0) < 0.5 and target.alt_m == 50.0
    assert ear.counts["commands_accepted"] == 1


@pytest.mark.timeout(60)
def test_mission_item_results_as_arducopter_gives_them(stock: ModuleType) -> None:
    ear = ear_for("multirotor", guided=False)
    assert one(ear.receive(frame(stock, item(stock, ear)))).type == stock.MAV_MISSION_ERROR  # not in GUIDED
    ear = ear_for("multirotor", guided=True)
    cases = [
        (dict(frame_=stock.MAV_FRAME_LOCAL_NED), stock.MAV_MISSION_UNSUPPORTED_FRAME),
        (dict(command=stock.MAV_CMD_NAV_LOITER_UNLIM), stock.MAV_MISSION_UNSUPPORTED),
        (dict(current=0), stock.MAV_MISSION_ERROR),  # a mission upload: not taken
        (dict(x=95 * 10**7), stock.MAV_MISSION_INVALID_PARAM5_X),
        (dict(z=math.nan), stock.MAV_MISSION_ERROR),
    ]
    for kwargs, want in cases:
        assert one(ear.receive(frame(stock, item(stock, ear, **kwargs)))).type == want, kwargs
    assert ear.flight._flight.override is not None and ear.flight._flight.override.kind == "guided"
    assert ear.counts["commands_rejected"] == len(cases)
    # GLOBAL_INT: z above mean sea level
    amsl = item(stock, ear, frame_=stock.MAV_FRAME_GLOBAL_INT, z=ear.flight.home[2] + 35.0)
    assert one(ear.receive(frame(stock, amsl))).type == stock.MAV_MISSION_ACCEPTED
    assert abs(ear.flight._flight.override.alt_m - 35.0) < 1e-6  # type: ignore[union-attr]


@pytest.mark.timeout(60)
def test_set_mode_and_do_set_mode_are_acked_and_change_the_mode(stock: ModuleType) -> None:
    ear = ear_for("fixed-wing", guided=False)
    ack = one(ear.receive(frame(stock, stock.MAVLink_set_mode_message(1, 1, 15))))
    assert (ack.get_type(), ack.command, ack.result) == ("COMMAND_ACK", 11, stock.MAV_RESULT_ACCEPTED)
    assert ear.flight.custom_mode == 15
    ack = one(ear.receive(frame(stock, stock.MAVLink_command_long_message(
        1, 1, stock.MAV_CMD_DO_SET_MODE, 0, 1.0, 12.0, 0, 0, 0, 0, 0))))
    assert (ack.command, ack.result) == (stock.MAV_CMD_DO_SET_MODE, stock.MAV_RESULT_ACCEPTED)
    assert ear.flight.custom_mode == 12
    ack = one(ear.receive(frame(stock, stock.MAVLink_set_mode_message(1, 1, 0))))  # MANUAL: not flown here
    assert ack.result == stock.MAV_RESULT_FAILED and ear.flight.custom_mode == 12
    assert ear.receive(frame(stock, stock.MAVLink_set_mode_message(7, 1, 15))) == []  # another system's
    assert ear.flight.custom_mode == 12


@pytest.mark.timeout(60)
def test_do_reposition_needs_guided_or_the_change_mode_flag(stock: ModuleType) -> None:
    ear = ear_for("multirotor", guided=False)
    lat, lon = ear.flight.frame.to_geodetic([-50.0], [90.0])

    def repo(flags: float, speed: float = -1.0) -> Any:
        return frame(stock, stock.MAVLink_command_int_message(
            1, 1, stock.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, stock.MAV_CMD_DO_REPOSITION, 0, 0, speed, flags, 0.0,
            math.nan, round(float(lat[0]) * 1e7), round(float(lon[0]) * 1e7), 45.0))

    assert one(ear.receive(repo(0.0))).result == stock.MAV_RESULT_DENIED  # ArduCopter: denied outside GUIDED
    ack = one(ear.receive(repo(1.0, speed=6.0)))  # MAV_DO_REPOSITION_FLAGS_CHANGE_MODE: GUIDED, then go
    assert (ack.command, ack.result) == (stock.MAV_CMD_DO_REPOSITION, stock.MAV_RESULT_ACCEPTED)
    assert ear.flight.custom_mode == 4
    leg = ear.flight._flight.override
    assert leg is not None and leg.speed_mps == 6.0 and abs(leg.x + 50.0) < 0.5  # type: ignore[union-attr]
    # DO_CHANGE_SPEED then applies to the target being flown
    ack = one(ear.receive(frame(stock, stock.MAVLink_command_long_message(
        1, 1, stock.MAV_CMD_DO_CHANGE_SPEED, 0, 1.0, 3.5, -1.0, 0, 0, 0, 0))))
    assert ack.result == stock.MAV_RESULT_ACCEPTED and ear.flight._flight.override.speed_mps == 3.5  # type: ignore
    ack = one(ear.receive(frame(stock, stock.MAVLink_command_long_message(
        1, 1, stock.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0))))
    assert ack.result == stock.MAV_RESULT_UNSUPPORTED
    plane = ear_for("fixed-wing", guided=False)
    assert one(plane.receive(repo(0.0))).result == stock.MAV_RESULT_FAILED  # ArduPlane says FAILED


@pytest.mark.timeout(60)
def test_garbage_is_counted_and_a_good_frame_after_it_still_works(stock: ModuleType) -> None:
    ear = ear_for("multirotor", guided=True)
    good = frame(stock, item(stock, ear))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    assert ear.receive(b"\xfd\xff\x00garbage\xfe\x03junk", datagram=True) == []  # a truncated frame
    assert ear.counts["bad_frames"] == 1
    assert ear.receive(bytes(bad_crc), datagram=True) == []
    assert ear.counts["bad_frames"] == 2
    assert ear.receive(b"junk before a frame" + good, datagram=True)[-1].type == stock.MAV_MISSION_ACCEPTED
    # a stream (TCP, serial) carries a frame split over reads, and junk between frames
    half = len(good) // 2
    assert ear.receive(b"\x00\x01" + good[:half]) == []
    assert one(ear.receive(good[half:])).type == stock.MAV_MISSION_ACCEPTED


@pytest.mark.timeout(60)
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=600), st.booleans())
def test_fuzzed_bytes_never_raise(data: bytes, datagram: bool) -> None:
    replies = _FUZZ_EAR.receive(data, datagram)
    assert isinstance(replies, list)
    assert all(r.get_type() in ("MISSION_ACK", "COMMAND_ACK") for r in replies)


@pytest.mark.timeout(60)
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(["item", "int", "long", "mode"]), cmd=st.sampled_from([16, 176, 178, 192, 22, 0]),
       fr=st.integers(0, 21), cur=st.integers(0, 255), p=st.lists(st.floats(allow_nan=True, allow_infinity=True,
                                                                            width=32), min_size=7, max_size=7),
       x=st.integers(-(2**31), 2**31 - 1), y=st.integers(-(2**31), 2**31 - 1), mode=st.integers(0, 2**32 - 1))
def test_fuzzed_fields_of_real_frames_never_raise(kind: str, cmd: int, fr: int, cur: int, p: list[float], x: int,
                                                  y: int, mode: int) -> None:
    mod = mavlink_dialect.load()
    if kind == "item":
        msg = mod.MAVLink_mission_item_int_message(1, 1, 0, fr, cmd, cur, 0, *p[:4], x, y, p[6], 0)
    elif kind == "int":
        msg = mod.MAVLink_command_int_message(1, 1, fr, cmd, cur, 0, *p[:4], x, y, p[6])
    elif kind == "long":
        msg = mod.MAVLink_command_long_message(1, 1, cmd, 0, *p)
    else:
        msg = mod.MAVLink_set_mode_message(1, 1, mode)
    enc = mod.MAVLink(None, 255, 190)
    enc.WIRE_PROTOCOL_VERSION = "2.0"
    replies = _FUZZ_EAR.receive(bytes(msg.pack(enc)), datagram=True)  # whole: junk the bytes fuzz left is dropped
    assert len(replies) == 1 and replies[0].get_type() in ("MISSION_ACK", "COMMAND_ACK")
    assert _FUZZ_EAR.flight.mode in (10, 11, 12, 13, 15)


_FUZZ_EAR = ear_for("multirotor", guided=True)

"""Stream requests to a real autopilot (services/runtime/mavlink/stream_requests.py), on stock pymavlink messages."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mav

from rssiloc.services.runtime.mavlink.stream_requests import NEEDED, RETRY_S, STALE_S, StreamRequests

M = mav.MAVLink(None, srcSystem=1, srcComponent=1)


def msg(m: Any) -> Any:
    return M.decode(bytearray(m.pack(M)))


def heartbeat(kind: int = mav.MAV_TYPE_QUADROTOR, ap: int = mav.MAV_AUTOPILOT_ARDUPILOTMEGA) -> Any:
    return msg(M.heartbeat_encode(kind, ap, 0, 0, 0))


def position() -> Any:
    return msg(M.global_position_int_encode(1000, 357275000, -786960000, 100000, 40000, 0, 0, 0, 0))


def intervals(reqs: list[tuple[tuple[int, int], str, dict[str, Any]]]) -> dict[int, float]:
    return {int(f["param1"]): f["param2"] for _t, name, f in reqs if name == "COMMAND_LONG"}


def test_each_needed_message_is_asked_for_at_its_rate_until_it_arrives() -> None:
    s = StreamRequests()
    assert s.due(0.0) == []  # no autopilot heard: nobody to ask
    s.on_message(heartbeat(), 0.0)
    first = s.due(0.0)
    assert intervals(first) == {mid: 1e6 / rate for mid, (_n, rate, _g) in NEEDED.items()}
    assert all(t == (1, 1) and f["command"] == 511 for t, _n, f in first)
    assert s.due(RETRY_S / 2) == []  # not more often than RETRY_S
    s.on_message(position(), RETRY_S)
    again = intervals(s.due(RETRY_S))
    assert 33 not in again and set(again) == set(NEEDED) - {33}  # what arrives is never asked again
    assert "GLOBAL_POSITION_INT" not in s.missing(RETRY_S) and "ATTITUDE" in s.missing(RETRY_S)


def test_a_reboot_that_loses_the_rates_is_asked_again() -> None:
    s = StreamRequests()
    s.on_message(heartbeat(), 0.0)
    s.on_message(position(), 0.0)
    s.due(0.0)
    assert 33 not in intervals(s.due(RETRY_S))
    assert 33 in intervals(s.due(STALE_S + RETRY_S))  # positions stopped (a reboot): asked again


def test_an_autopilot_that_refuses_set_message_interval_gets_request_data_stream() -> None:
    s = StreamRequests()
    s.on_message(heartbeat(), 0.0)
    s.due(0.0)
    s.on_message(msg(M.command_ack_encode(511, mav.MAV_RESULT_UNSUPPORTED)), 0.5)
    legacy = s.due(RETRY_S)
    assert {f["req_stream_id"] for _t, name, f in legacy if name == "REQUEST_DATA_STREAM"} == {6, 10, 12}
    assert all(name == "REQUEST_DATA_STREAM" for _t, name, _f in legacy)


def test_ground_stations_and_the_flag() -> None:
    s = StreamRequests()
    s.on_message(heartbeat(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID), 0.0)
    assert s.due(0.0) == [] and s.missing(0.0) == []  # a GCS is nobody to ask
    off = StreamRequests(enabled=False)
    off.on_message(heartbeat(), 0.0)
    assert off.due(0.0) == []

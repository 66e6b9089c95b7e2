"""Issue 24 item 3: the autopilot's address is pinned. The first autopilot HEARTBEAT pins where it came from (or the
--autopilot-address); the autopilot's heartbeats and answers from elsewhere are refused unless moving is allowed (a
signed link, or --autopilot-may-move); other components and systems are never held back."""

from __future__ import annotations

from typing import Any

from rssiloc.services.ingest.pinning import AddressPins
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect

MOD = mavlink_dialect.load()
AP, STRANGER, NEW = ("127.0.0.1", 14551), ("127.0.0.1", 40000), ("127.0.0.1", 14600)


def heartbeat(sysid: int = 1, compid: int = 1, mav_type: int = 1, autopilot: int = 3, mode: int = 15) -> Any:
    m = MOD.MAVLink_heartbeat_message(mav_type, autopilot, 129, mode, 4, 3)
    m._header = MOD.MAVLink_header(m.id, srcSystem=sysid, srcComponent=compid)  # a decoded frame: its sender's ids
    return m


def mission_ack(sysid: int = 1, compid: int = 1) -> Any:
    m = MOD.MAVLink_mission_ack_message(255, 190, 0, 0)
    m._header = MOD.MAVLink_header(m.id, srcSystem=sysid, srcComponent=compid)
    return m


def test_the_first_heartbeat_pins_and_a_strangers_is_refused() -> None:
    pins = AddressPins()
    assert pins.admit(heartbeat(), AP) is None and pins.send_to(1, 1) == AP
    assert pins.admit(heartbeat(mode=15), STRANGER) == "autopilot_address"  # the autopilot's own ids, elsewhere
    assert pins.admit(mission_ack(), STRANGER) == "autopilot_address"  # a forged answer too
    assert pins.send_to(1, 1) == AP and pins.moves == 0
    assert pins.admit(heartbeat(mode=5), AP) is None and pins.admit(mission_ack(), AP) is None


def test_other_components_and_systems_pass() -> None:
    pins = AddressPins()
    assert pins.admit(heartbeat(), AP) is None
    assert pins.admit(heartbeat(compid=191, mav_type=18, autopilot=8), STRANGER) is None  # the onboard computer
    assert pins.admit(heartbeat(sysid=255, compid=190, mav_type=6, autopilot=8), STRANGER) is None  # a GCS
    assert pins.admit(heartbeat(sysid=2), STRANGER) is None and pins.send_to(2, 1) == STRANGER  # system 2's own
    assert pins.admit(mission_ack(sysid=3), STRANGER) is None  # no autopilot 3 yet: the book ignores it anyway


def test_a_move_needs_a_signed_link_or_the_flag() -> None:
    pins = AddressPins(may_move=True)
    assert pins.admit(heartbeat(), AP) is None
    assert pins.admit(heartbeat(), NEW) is None and pins.send_to(1, 1) == NEW and pins.moves == 1
    assert pins.admit(mission_ack(), AP) == "autopilot_address"  # answers follow the heartbeat's address only
    assert pins.admit(mission_ack(), NEW) is None


def test_a_given_address_holds_from_the_first_heartbeat() -> None:
    pins = AddressPins(given=AP)
    assert pins.admit(heartbeat(), STRANGER) == "autopilot_address"  # not even first come, first pinned
    assert pins.send_to(1, 1) == AP
    assert pins.admit(heartbeat(), AP) is None


def test_a_stream_has_no_address_and_nothing_moves() -> None:
    pins = AddressPins()
    assert pins.admit(heartbeat(), None) is None and pins.admit(heartbeat(), None) is None
    assert pins.send_to(1, 1) is None and pins.moves == 0

"""Issue 15 item 3: the autopilot's HEARTBEAT -> AutopilotState (mode names, guided, who the autopilot is), through the
reader and the decoder; a fuzz of the new decoder path."""

from __future__ import annotations

import logging
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from rssiloc.schemas.messages import AutopilotState
from rssiloc.schemas.validation import encode
from rssiloc.services.ingest import autopilot
from rssiloc.services.ingest.decoder import Decoder
from rssiloc.services.ingest.reader import MessageReader
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect

MOD = mavlink_dialect.load()
NO = 32767
T0_US = 1_700_000_000_000_000
ARMED_CUSTOM = 1 | 128  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_SAFETY_ARMED
PX4_HOLD = (3 << 24) | (4 << 16)
FUZZ = settings(max_examples=300, deadline=None)


def pipeline(vehicle: str | None = None) -> tuple[MessageReader, Decoder, Counters]:
    counters = Counters(logging.getLogger("test"))
    return MessageReader(counters), Decoder(counters, vehicle), counters


def heartbeat(sysid: int, compid: int, mav_type: int, ap: int, base: int, custom: int) -> bytes:
    mav = MOD.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return bytes(mav.heartbeat_encode(mav_type, ap, base, custom, 4).pack(mav))


def scan(sysid: int, t_us: int, compid: int = 191) -> bytes:
    mav = MOD.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return bytes(mav.rssi_scan_encode(t_us, 473_977_000, 85_455_000, 500_000, 100_000,
                                      [-5000, NO, NO, NO, NO, NO, NO, NO]).pack(mav))


def feed(reader: MessageReader, decoder: Decoder, *frames: bytes) -> list[Any]:
    return [out for f in frames for m in reader.unit(f) for _, out in decoder.on_message(m)]


def states(outs: list[Any]) -> list[AutopilotState]:
    return [o for o in outs if isinstance(o, AutopilotState)]


def test_mode_names_and_guided_for_arduplane_arducopter_and_px4() -> None:
    cases = [  # (autopilot, MAV_TYPE, base_mode, custom_mode) -> (mode, guided)
        ((3, 1, ARMED_CUSTOM, 15), ("GUIDED", True)),  # ArduPlane GUIDED
        ((3, 1, ARMED_CUSTOM, 11), ("RTL", False)),
        ((3, 1, ARMED_CUSTOM, 5), ("FBWA", False)),
        ((3, 20, ARMED_CUSTOM, 15), ("GUIDED", True)),  # a QuadPlane (MAV_TYPE_VTOL_QUADROTOR) flies ArduPlane
        ((3, 2, ARMED_CUSTOM, 4), ("GUIDED", True)),  # ArduCopter GUIDED
        ((3, 2, ARMED_CUSTOM, 15), ("AUTOTUNE", False)),  # 15 is GUIDED only on a plane
        ((3, 13, ARMED_CUSTOM, 5), ("LOITER", False)),  # hexarotor
        ((3, 1, 128, 15), ("UNKNOWN", False)),  # custom mode not enabled: the number means nothing
        ((3, 1, ARMED_CUSTOM, 99), ("UNKNOWN", False)),
        ((12, 2, ARMED_CUSTOM, PX4_HOLD), ("LOITER", True)),  # PX4 Hold = AUTO.LOITER: DO_REPOSITION works there
        ((12, 2, ARMED_CUSTOM, 6 << 16), ("OFFBOARD", False)),
        ((12, 1, ARMED_CUSTOM, (4 << 24) | (4 << 16)), ("MISSION", False)),
        ((12, 2, ARMED_CUSTOM, (5 << 24) | (4 << 16)), ("RTL", False)),
        ((0, 2, ARMED_CUSTOM, 4), ("UNKNOWN", False)),  # a generic autopilot: never commanded
    ]
    for (ap, kind, base, custom), want in cases:
        got = (autopilot.mode_name(ap, kind, base, custom), autopilot.is_guided(ap, kind, base, custom))
        assert got == want, (ap, kind, base, custom)


def test_only_component_1_that_is_no_gcs_is_the_autopilot() -> None:
    assert autopilot.is_autopilot(1, 1, 3)
    assert autopilot.is_autopilot(1, 2, 12)
    assert not autopilot.is_autopilot(191, 18, 8)  # the onboard computer
    assert not autopilot.is_autopilot(191, 1, 3)
    assert not autopilot.is_autopilot(1, 6, 8)  # a GCS that calls itself component 1
    assert not autopilot.is_autopilot(1, 1, 8)  # MAV_AUTOPILOT_INVALID


def test_heartbeats_publish_autopilot_state_stamped_with_the_vehicle_source_clock() -> None:
    reader, decoder, counters = pipeline()
    early = feed(reader, decoder, heartbeat(1, 1, 1, 3, ARMED_CUSTOM, 15))
    assert early == [] and counters["heartbeats_unsynced"] == 1  # no source time yet: nothing to stamp it with
    feed(reader, decoder, scan(1, T0_US))  # the RSSI sensor (component 191) gives system 1 its clock
    outs = feed(reader, decoder, heartbeat(1, 1, 1, 3, ARMED_CUSTOM, 15), heartbeat(1, 191, 18, 8, 0, 0),
                heartbeat(255, 190, 6, 8, 0, 0), scan(1, T0_US + 2_000_000), heartbeat(1, 1, 1, 3, ARMED_CUSTOM, 11))
    got = states(outs)
    assert [(s.t_ns, s.vehicle, s.mode, s.guided, s.armed) for s in got] == [
        (T0_US * 1000, "v1", "GUIDED", True, True), ((T0_US + 2_000_000) * 1000, "v1", "RTL", False, True)]
    assert (got[0].autopilot, got[0].vehicle_type, got[0].base_mode, got[0].custom_mode) == (3, 1, ARMED_CUSTOM, 15)
    assert decoder.vehicle_ids == ["v1"]  # the GCS and the onboard computer made no vehicle
    assert decoder.autopilot_of("v1") == (1, 1)
    assert decoder.vehicle_counters("v1")["heartbeats"] == 2 and decoder.vehicle_counters("v1")["mode_changes"] == 1
    assert decoder.shared["heartbeats_other"] == 2
    assert decoder.clocks["v1"] == ((T0_US + 2_000_000) * 1000, None)  # no fix yet: home's altitude unknown


def test_a_fixed_vehicle_id_is_claimed_by_the_first_autopilot_and_others_are_rejected() -> None:
    reader, decoder, counters = pipeline("uav1")
    feed(reader, decoder, heartbeat(7, 1, 2, 3, ARMED_CUSTOM, 4), scan(7, T0_US))
    outs = feed(reader, decoder, heartbeat(7, 1, 2, 3, ARMED_CUSTOM, 4), heartbeat(8, 1, 2, 3, ARMED_CUSTOM, 4))
    assert [(s.vehicle, s.mode) for s in states(outs)] == [("uav1", "GUIDED")]
    assert counters["rejected_other_system"] == 1


@FUZZ
@given(st.integers(1, 255), st.integers(0, 255), st.integers(0, 255), st.integers(0, 255), st.integers(0, 255),
       st.integers(0, 2**32 - 1), st.booleans())
def test_any_heartbeat_never_raises_and_what_it_makes_is_a_valid_state(sysid: int, compid: int, mav_type: int, ap: int,
                                                                       base: int, custom: int, synced: bool) -> None:
    reader, decoder, counters = pipeline()
    if synced:
        feed(reader, decoder, scan(sysid, T0_US))
    outs = feed(reader, decoder, heartbeat(sysid, compid, mav_type, ap, base, custom))
    assert counters["rejected_internal_error"] == 0 and counters["rejected_decode_error"] == 0
    made = states(outs)
    assert len(made) == len(outs)
    should = synced and autopilot.is_autopilot(compid, mav_type, ap)
    assert len(made) == (1 if should else 0)
    for s in made:
        encode(s)  # the schema's checks pass
        assert s.vehicle == f"v{sysid}" and s.t_ns == T0_US * 1000 and s.armed == bool(base & 128)
        hold = ap == 12 and (custom >> 16) & 0xFF == 4 and custom >> 24 == 3
        ardupilot_guided = ap == 3 and base & 1 and s.mode == "GUIDED"
        assert s.guided == bool(hold or ardupilot_guided)

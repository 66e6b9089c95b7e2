"""The autopilot's HEARTBEAT -> AutopilotState: who the autopilot is, its flight mode, and whether it takes guided
go-to commands (no I/O).

Entry: `state(t_ns, vehicle, m)`, `is_guided`, `mode_name`. Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import re
from typing import Any

from pymavlink import mavutil

from rssiloc.schemas.messages import AutopilotState

COMP_AUTOPILOT = 1  # MAV_COMP_ID_AUTOPILOT1
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
FLAG_CUSTOM_MODE = 1  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
FLAG_ARMED = 128  # MAV_MODE_FLAG_SAFETY_ARMED
PX4_MAIN_AUTO, PX4_SUB_LOITER = 4, 3
UNKNOWN = "UNKNOWN"
FIXED_WING_TYPES = frozenset({1, 19, 20, 21, 22, 23, 24, 25})  # fixed wing and the VTOLs ArduPlane flies
_NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")  # schemas' Id: a name outside it is UNKNOWN


def is_autopilot(compid: int, mav_type: int, autopilot: int) -> bool:
    """Whether a HEARTBEAT from component `compid` with this MAV_TYPE and MAV_AUTOPILOT is the system's autopilot."""
    return compid == COMP_AUTOPILOT and mav_type != MAV_TYPE_GCS and autopilot != MAV_AUTOPILOT_INVALID


def mode_name(autopilot: int, mav_type: int, base_mode: int, custom_mode: int) -> str:
    """The flight mode's name (GUIDED, AUTO, LOITER, RTL, FBWA, ...), UNKNOWN when the tables have none."""
    if autopilot == MAV_AUTOPILOT_PX4:
        name = mavutil.interpret_px4_mode(base_mode, custom_mode)
    elif autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA and base_mode & FLAG_CUSTOM_MODE:
        name = mavutil.AP_MAV_TYPE_MODE_MAP_DEFAULT.get(mav_type, {}).get(custom_mode, UNKNOWN)
    else:
        name = UNKNOWN
    return name if _NAME.match(name) else UNKNOWN


def is_guided(autopilot: int, mav_type: int, base_mode: int, custom_mode: int) -> bool:
    """Whether the autopilot is in the mode that flies a guided go-to (see the module docstring)."""
    if autopilot == MAV_AUTOPILOT_PX4:
        return (custom_mode >> 16) & 0xFF == PX4_MAIN_AUTO and (custom_mode >> 24) & 0xFF == PX4_SUB_LOITER
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return mode_name(autopilot, mav_type, base_mode, custom_mode) == "GUIDED"
    return False


def state(t_ns: int, vehicle: str, m: Any) -> AutopilotState:
    """The AutopilotState of one autopilot HEARTBEAT `m` (fields type, autopilot, base_mode, custom_mode)."""
    ap, kind, base, custom = int(m.autopilot), int(m.type), int(m.base_mode), int(m.custom_mode)
    return AutopilotState(t_ns, vehicle, ap, kind, base, custom, mode_name(ap, kind, base, custom),
                          is_guided(ap, kind, base, custom), bool(base & FLAG_ARMED))

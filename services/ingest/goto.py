"""A GuidanceCommand -> the MAVLink messages that fly the autopilot there (no I/O; packing and signing are the
commander's).

Entry: `messages(mod, cmd, to, style, home_amsl_m)`. Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from rssiloc.schemas.messages import GuidanceCommand

MISSION_ITEM = "mission-item"
REPOSITION = "reposition"
STYLES = (MISSION_ITEM, REPOSITION)

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_REPOSITION = 192
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
CURRENT_GUIDED = 2
MISSION_TYPE_MISSION = 0
SPEED_AIR, SPEED_GROUND = 0, 1
UNCHANGED = -1.0  # DO_CHANGE_SPEED / DO_REPOSITION: keep the autopilot's own value


@dataclass(frozen=True, slots=True)
class Target:
    """Who the command goes to: the autopilot's system and component ids, and whether it flies a fixed wing."""

    sysid: int
    compid: int
    fixed_wing: bool


def deg_e7(deg: float) -> int:
    """Degrees -> MAVLink's int32 degE7 (rounded, not truncated: truncation moves a point up to 1.1 cm)."""
    return round(deg * 1e7)


def speed_message(mod: Any, cmd: GuidanceCommand, to: Target) -> Any | None:
    """COMMAND_LONG MAV_CMD_DO_CHANGE_SPEED for the command's speed, None when it has none."""
    if cmd.speed_mps is None:
        return None
    kind = SPEED_AIR if to.fixed_wing else SPEED_GROUND
    return mod.MAVLink_command_long_message(to.sysid, to.compid, MAV_CMD_DO_CHANGE_SPEED, 0, float(kind),
                                            float(cmd.speed_mps), UNCHANGED, 0.0, 0.0, 0.0, 0.0)


def mission_item(mod: Any, cmd: GuidanceCommand, to: Target) -> Any:
    """MISSION_ITEM_INT current=2 MAV_CMD_NAV_WAYPOINT in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT (see the module)."""
    return mod.MAVLink_mission_item_int_message(
        to.sysid, to.compid, 0, FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_CMD_NAV_WAYPOINT, CURRENT_GUIDED, 0,
        0.0, 0.0, float(cmd.loiter_radius_m), math.nan, deg_e7(cmd.lat), deg_e7(cmd.lon), float(cmd.rel_alt_m),
        MISSION_TYPE_MISSION)


def reposition(mod: Any, cmd: GuidanceCommand, to: Target, home_amsl_m: float) -> Any:
    """COMMAND_INT MAV_CMD_DO_REPOSITION in MAV_FRAME_GLOBAL_INT, z above mean sea level (see the module)."""
    speed = UNCHANGED if cmd.speed_mps is None else float(cmd.speed_mps)
    yaw = 0.0 if to.fixed_wing else math.nan
    return mod.MAVLink_command_int_message(
        to.sysid, to.compid, FRAME_GLOBAL_INT, MAV_CMD_DO_REPOSITION, 0, 0, speed, 0.0, float(cmd.loiter_radius_m),
        yaw, deg_e7(cmd.lat), deg_e7(cmd.lon), float(home_amsl_m + cmd.rel_alt_m))


def messages(mod: Any, cmd: GuidanceCommand, to: Target, style: str, home_amsl_m: float | None) -> list[Any]:
    """The messages to send for `cmd`, in order (the go-to last). `home_amsl_m` is needed for `reposition`."""
    if style == REPOSITION:
        if home_amsl_m is None:
            raise ValueError("reposition needs home's altitude above mean sea level (no GLOBAL_POSITION_INT yet)")
        return [reposition(mod, cmd, to, home_amsl_m)]
    speed = speed_message(mod, cmd, to)
    return ([speed] if speed is not None else []) + [mission_item(mod, cmd, to)]

"""The simulated autopilot's ear: MAVLink bytes from the link -> what ArduPilot would do with them, and its answers.

Entry: `AutopilotLink.receive(data, datagram)` -> the answers; nothing a peer sends raises.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from typing import Any

from rssiloc.schemas.messages import GuidanceCommand
from rssiloc.services.simulator.guidance import MODE_GUIDED
from rssiloc.services.simulator.live import LiveFlight

log = logging.getLogger("rssiloc.simulator")

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_REPOSITION = 192
MSG_ID_SET_MODE = 11
FRAMES_AMSL = (0, 5)  # MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT
FRAMES_REL = (3, 6)  # MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MAV_MISSION_ACCEPTED, MAV_MISSION_ERROR, MAV_MISSION_UNSUPPORTED_FRAME, MAV_MISSION_UNSUPPORTED = 0, 1, 2, 3
MAV_MISSION_INVALID_PARAM5_X, MAV_MISSION_INVALID_PARAM6_Y = 10, 11
MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED, MAV_RESULT_FAILED = 0, 2, 3, 4
REPOSITION_CHANGE_MODE = 1


class AutopilotLink:
    """Parse what arrives on the link and obey it on `flight`; `receive` returns the answers to send (messages,
    packed by the caller with the autopilot's encoder). Counters: frames, bad_frames, ignored, commands_accepted,
    commands_rejected, mode_changes."""

    def __init__(self, flight: LiveFlight, dialect: Any, sysid: int = 1, compid: int = 1) -> None:
        self.flight = flight
        self.mod = dialect
        self.sysid, self.compid = sysid, compid
        self.parser = dialect.MAVLink(None, 255, 0)
        self.parser.robust_parsing = True  # a bad frame becomes MAVLink_bad_data instead of an exception
        self.counts: Counter[str] = Counter()
        self.t_ns = 0  # the source time of the latest step, stamped on the GuidanceCommands made from the link

    def _reset(self) -> None:
        self.parser = self.mod.MAVLink(None, 255, 0)
        self.parser.robust_parsing = True

    def receive(self, data: bytes, datagram: bool = False) -> list[Any]:
        """Feed bytes from the link; the answers (MAVLink message objects) to what they held. A `datagram` (UDP)
        holds whole frames: what is left of it unparsed is a bad frame, not the start of the next datagram's, and
        bytes left from a stream before it are not its start either."""
        if datagram and self.parser.buf_len() > 0:
            self.counts["bad_frames"] += 1
            self._reset()
        try:
            msgs = self.parser.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises many kinds on garbage: count, never die
            self.counts["bad_frames"] += 1
            log.debug("bad bytes from the link: %s", exc)
            self._reset()
            return []
        if datagram and self.parser.buf_len() > 0:
            self.counts["bad_frames"] += 1
            self._reset()
        out: list[Any] = []
        for msg in msgs:
            try:
                out.extend(self.handle(msg))
            except Exception as exc:  # a frame that decodes to nonsense: count, never die
                self.counts["bad_frames"] += 1
                log.warning("could not handle %s from the link: %s", msg.get_type(), exc)
        return out

    def _for_us(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.sysid) and tc in (0, self.compid)

    def handle(self, msg: Any) -> list[Any]:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.counts["bad_frames"] += 1
            return []
        self.counts["frames"] += 1
        if kind == "SET_MODE":
            if getattr(msg, "target_system", 0) not in (0, self.sysid):
                return self._ignored()
            return [self._ack(MSG_ID_SET_MODE, self._set_mode(msg.custom_mode), msg)]
        if kind not in ("MISSION_ITEM_INT", "MISSION_ITEM", "COMMAND_LONG", "COMMAND_INT") or not self._for_us(msg):
            return self._ignored()
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return [self.mod.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                         self._mission_item(msg, kind == "MISSION_ITEM_INT"),
                                                         getattr(msg, "mission_type", 0))]
        return [self._ack(msg.command, self._command(msg, kind == "COMMAND_INT"), msg)]

    def _ignored(self) -> list[Any]:
        self.counts["ignored"] += 1
        return []

    def _ack(self, command: int, result: int, msg: Any) -> Any:
        return self.mod.MAVLink_command_ack_message(int(command), int(result), 0, 0, msg.get_srcSystem(),
                                                    msg.get_srcComponent())

    def _set_mode(self, custom_mode: float) -> int:
        try:
            ok = self.flight.set_mode(int(custom_mode))
        except (ValueError, OverflowError):
            ok = False
        self.counts["mode_changes" if ok else "modes_refused"] += 1
        return MAV_RESULT_ACCEPTED if ok else MAV_RESULT_FAILED

    def _where(self, frame: int, x: float, y: float, z: float, is_int: bool) -> tuple[float, float, float] | None:
        """(lat, lon, altitude above home) of a point in `frame`; None for a frame not taken."""
        lat, lon = (x / 1e7, y / 1e7) if is_int else (x, y)
        if frame in FRAMES_REL:
            return lat, lon, float(z)
        if frame in FRAMES_AMSL:
            return lat, lon, float(z) - self.flight.home[2]
        return None

    def _go(self, lat: float, lon: float, rel_alt: float, radius: float, speed: float | None) -> tuple[bool, str]:
        cmd = GuidanceCommand(t_ns=self.flight.t_ns, vehicle=self.flight.vehicle, seq=0, lat=lat, lon=lon,
                              rel_alt_m=rel_alt, loiter_radius_m=abs(radius) if math.isfinite(radius) else 0.0,
                              speed_mps=speed)
        ok, why = self.flight.command(cmd)
        self.counts["commands_accepted" if ok else "commands_rejected"] += 1
        if not ok:
            log.info("guided go-to refused: %s", why)
        return ok, why

    def _mission_item(self, msg: Any, is_int: bool) -> int:
        if msg.current != 2:
            self.counts["commands_rejected"] += 1
            return MAV_MISSION_ERROR  # a mission upload: not taken by this simulator
        if msg.command != MAV_CMD_NAV_WAYPOINT:
            self.counts["commands_rejected"] += 1
            return MAV_MISSION_UNSUPPORTED
        where = self._where(msg.frame, msg.x, msg.y, msg.z, is_int)
        if where is None:
            self.counts["commands_rejected"] += 1
            return MAV_MISSION_UNSUPPORTED_FRAME
        lat, lon, rel = where
        if not (math.isfinite(lat) and -90.0 <= lat <= 90.0):
            self.counts["commands_rejected"] += 1
            return MAV_MISSION_INVALID_PARAM5_X
        if not (math.isfinite(lon) and -180.0 <= lon <= 180.0):
            self.counts["commands_rejected"] += 1
            return MAV_MISSION_INVALID_PARAM6_Y
        if not math.isfinite(rel):
            self.counts["commands_rejected"] += 1
            return MAV_MISSION_ERROR
        ok, _ = self._go(lat, lon, rel, msg.param3, None)
        return MAV_MISSION_ACCEPTED if ok else MAV_MISSION_ERROR

    def _command(self, msg: Any, is_int: bool) -> int:
        if msg.command == MAV_CMD_DO_SET_MODE:
            return self._set_mode(msg.param2)
        if msg.command == MAV_CMD_DO_CHANGE_SPEED:
            if not (math.isfinite(msg.param2) and msg.param2 > 0):
                return MAV_RESULT_FAILED
            self.flight.set_speed(float(msg.param2))
            return MAV_RESULT_ACCEPTED
        if msg.command == MAV_CMD_DO_REPOSITION and is_int:
            return self._reposition(msg)
        self.counts["unsupported_commands"] += 1
        return MAV_RESULT_UNSUPPORTED

    def _reposition(self, msg: Any) -> int:
        failed = MAV_RESULT_DENIED if self.flight.airframe == "multirotor" else MAV_RESULT_FAILED
        where = self._where(msg.frame, msg.x, msg.y, msg.z, True)
        if where is None or not all(math.isfinite(v) for v in where):
            self.counts["commands_rejected"] += 1
            return MAV_RESULT_FAILED
        lat, lon, rel = where
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            self.counts["commands_rejected"] += 1
            return MAV_RESULT_FAILED
        if self.flight.mode != MODE_GUIDED:
            flags = int(msg.param2) if math.isfinite(msg.param2) else 0
            if not flags & REPOSITION_CHANGE_MODE:
                self.counts["commands_rejected"] += 1
                return failed
            self._set_mode(self.flight.custom_mode_of(MODE_GUIDED))
        speed = float(msg.param1) if math.isfinite(msg.param1) and msg.param1 > 0 else None
        ok, _ = self._go(lat, lon, rel, msg.param3, speed)
        return MAV_RESULT_ACCEPTED if ok else failed

"""Asking a real autopilot for the messages ingest and a companion (sensor, radio world) need: ArduPilot (and PX4)
stream almost nothing until a ground station or companion requests rates (issue 25: ingest against ArduCopter SITL
saw 124 heartbeats and nothing else).

Entry: `StreamRequests` (`on_message`, `due`, `missing`). Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_RESULT_ACCEPTED = 0
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
# message id -> (name, rate Hz, REQUEST_DATA_STREAM group: MAV_DATA_STREAM_POSITION 6, EXTRA1 10, EXTRA3 12)
NEEDED: dict[int, tuple[str, float, int]] = {
    33: ("GLOBAL_POSITION_INT", 5.0, 6),
    30: ("ATTITUDE", 10.0, 10),
    2: ("SYSTEM_TIME", 1.0, 12),
}
STALE_S = 5.0  # a needed message not heard this long is requested (again)
RETRY_S = 2.0  # at most one request per message this often
UNANSWERED_TO_FALLBACK = 2  # SET_MESSAGE_INTERVAL requests left unanswered before the older request is used


@dataclass
class _Autopilot:
    heard: dict[int, float] = field(default_factory=dict)  # message id -> wall time last heard
    asked: dict[int, float] = field(default_factory=dict)  # message id -> wall time last requested
    unanswered: int = 0
    legacy: bool = False  # SET_MESSAGE_INTERVAL refused: REQUEST_DATA_STREAM from now on


@dataclass
class StreamRequests:
    """Which requests to send to which autopilot. `enabled` False (--no-stream-requests): never any."""

    enabled: bool = True
    autopilots: dict[tuple[int, int], _Autopilot] = field(default_factory=dict)
    sent: int = 0

    def on_message(self, msg: Any, now_s: float) -> None:
        """Note what an autopilot sends (its HEARTBEAT makes it one; COMMAND_ACK of 511 says what it supports)."""
        sysid, compid, kind = msg.get_srcSystem(), msg.get_srcComponent(), msg.get_type()
        if kind == "HEARTBEAT":
            if getattr(msg, "type", None) == MAV_TYPE_GCS or getattr(msg, "autopilot", None) == MAV_AUTOPILOT_INVALID:
                return
            self.autopilots.setdefault((sysid, compid), _Autopilot())
        ap = self.autopilots.get((sysid, compid)) or next(
            (a for (s, _c), a in self.autopilots.items() if s == sysid), None)  # messages from its other components
        if ap is None:
            return
        mid = msg.get_msgId()
        if mid in NEEDED:
            ap.heard[mid] = now_s
        if kind == "COMMAND_ACK" and getattr(msg, "command", None) == MAV_CMD_SET_MESSAGE_INTERVAL:
            ap.unanswered = 0
            if msg.result != MAV_RESULT_ACCEPTED:
                ap.legacy = True

    def due(self, now_s: float) -> list[tuple[tuple[int, int], str, dict[str, Any]]]:
        """The requests to send now: ((sysid, compid) target, message name, fields)."""
        if not self.enabled:
            return []
        out: list[tuple[tuple[int, int], str, dict[str, Any]]] = []
        for (sysid, compid), ap in self.autopilots.items():
            groups_asked: set[int] = set()
            for mid, (_name, rate_hz, group) in NEEDED.items():
                if now_s - ap.heard.get(mid, -1e18) < STALE_S or now_s - ap.asked.get(mid, -1e18) < RETRY_S:
                    continue
                ap.asked[mid] = now_s
                if ap.legacy:
                    if group in groups_asked:
                        continue
                    groups_asked.add(group)
                    out.append(((sysid, compid), "REQUEST_DATA_STREAM", {
                        "target_system": sysid, "target_component": compid, "req_stream_id": group,
                        "req_message_rate": max(1, round(rate_hz)), "start_stop": 1}))
                else:
                    ap.unanswered += 1
                    if ap.unanswered > UNANSWERED_TO_FALLBACK * len(NEEDED):
                        ap.legacy = True
                    out.append(((sysid, compid), "COMMAND_LONG", {
                        "target_system": sysid, "target_component": compid,
                        "command": MAV_CMD_SET_MESSAGE_INTERVAL, "confirmation": 0, "param1": float(mid),
                        "param2": 1e6 / rate_hz, "param3": 0.0, "param4": 0.0, "param5": 0.0, "param6": 0.0,
                        "param7": 0.0}))
        self.sent += len(out)
        return out

    def missing(self, now_s: float) -> list[str]:
        """The needed messages some autopilot has not sent for STALE_S (for the status), sorted."""
        return sorted({NEEDED[mid][0] for ap in self.autopilots.values() for mid in NEEDED
                       if now_s - ap.heard.get(mid, -1e18) >= STALE_S})

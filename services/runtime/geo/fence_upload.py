"""Push a fence to the autopilot and read it back (`rssiloc mavlink fence`): the MAVLink mission protocol with
mission_type FENCE (MISSION_COUNT, then MISSION_ITEM_INT for each MISSION_REQUEST(_INT), then MISSION_ACK; read back
with MISSION_REQUEST_LIST), then FENCE_TYPE (polygon bit added), FENCE_ACTION and FENCE_ENABLE set by PARAM_SET and
confirmed by PARAM_VALUE. Items are fence_items.py's. Every wait has a bound; a refusal is a FenceUploadError naming
what the autopilot answered.
"""

from __future__ import annotations

import time
from typing import Any

from rssiloc.services.runtime.geo.fence_items import FENCE_TYPE_POLYGON, MAV_MISSION_TYPE_FENCE, FenceItem

MAV_MISSION_ACCEPTED = 0
# ArduPilot answers an item it did not expect (a duplicate of one it re-requested while ours was in flight) with this,
# and goes on asking for the one it wants: not the end of the transfer (Mission Planner reads it the same way)
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_PARAM_TYPE_REAL32 = 9  # ArduPilot stores each parameter in its own type whatever is sent
RETRIES = 5  # a request or PARAM_SET sent again this many times before giving up (a lossy link)


class FenceUploadError(RuntimeError):
    """The autopilot refused or did not answer: one line saying which step and what it said."""


class FenceLink:
    """The autopilot at (`sysid`, `compid`) on a pymavlink connection `m` (its `mav` encoder is ours)."""

    def __init__(self, m: Any, sysid: int, compid: int, timeout_s: float = 5.0) -> None:
        self.m, self.target, self.timeout_s = m, (sysid, compid), timeout_s

    def _recv(self, kinds: tuple[str, ...], timeout_s: float, match: Any = None) -> Any | None:
        """The next message of `kinds` from the autopilot (and `match(msg)`, when given) within timeout_s."""
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            msg = self.m.recv_match(type=list(kinds), blocking=True, timeout=min(left, 0.5))
            if msg is not None and msg.get_srcSystem() == self.target[0] and (match is None or match(msg)):
                return msg
        return None

    def _param_value(self, name: str) -> Any | None:
        # ArduPilot sends other PARAM_VALUEs unasked (a barometer's ground pressure at start-up): wait for ours
        return self._recv(("PARAM_VALUE",), self.timeout_s, lambda m: m.param_id.rstrip("\x00") == name)

    def upload(self, items: list[FenceItem], mission_type: int = MAV_MISSION_TYPE_FENCE) -> None:
        """Items as MISSION_ITEM_INT (param1 = `vertices`, x/y degE7, z, frame) of `mission_type` (a fence by
        default; 0 = a mission, whose item 0 ArduPilot takes as home)."""
        sysid, compid = self.target
        self.m.mav.mission_count_send(sysid, compid, len(items), mission_type)
        sent_any = False
        while True:
            msg = self._recv(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), self.timeout_s)
            if msg is None:
                raise FenceUploadError(f"no answer to the fence's {'items' if sent_any else 'MISSION_COUNT'} "
                                       f"in {self.timeout_s} s")
            if msg.get_type() == "MISSION_ACK":
                if getattr(msg, "mission_type", mission_type) != mission_type:
                    continue
                if msg.type == MAV_MISSION_INVALID_SEQUENCE and sent_any:
                    continue
                if msg.type != MAV_MISSION_ACCEPTED:
                    raise FenceUploadError(f"the autopilot refused the upload: MISSION_ACK type {msg.type}")
                return
            if getattr(msg, "mission_type", mission_type) != mission_type:
                continue
            seq = int(msg.seq)
            if not 0 <= seq < len(items):
                raise FenceUploadError(f"the autopilot asked for item {seq} of {len(items)}")
            it = items[seq]
            self.m.mav.mission_item_int_send(sysid, compid, seq, it.frame, it.command, 0, 1,
                                             float(it.vertices), 0.0, 0.0, 0.0, it.lat_e7, it.lon_e7, float(it.z),
                                             mission_type)
            sent_any = True

    def download(self) -> list[FenceItem]:
        sysid, compid = self.target
        for _ in range(RETRIES):
            self.m.mav.mission_request_list_send(sysid, compid, MAV_MISSION_TYPE_FENCE)
            count = self._recv(("MISSION_COUNT",), self.timeout_s)
            if count is not None and getattr(count, "mission_type", 1) == MAV_MISSION_TYPE_FENCE:
                break
        else:
            raise FenceUploadError("no MISSION_COUNT for the fence read-back")
        out: list[FenceItem] = []
        for seq in range(int(count.count)):
            for _ in range(RETRIES):
                self.m.mav.mission_request_int_send(sysid, compid, seq, MAV_MISSION_TYPE_FENCE)
                it = self._recv(("MISSION_ITEM_INT",), self.timeout_s)
                if it is not None and int(it.seq) == seq:
                    out.append(FenceItem(int(it.command), round(it.param1), int(it.x), int(it.y)))
                    break
            else:
                raise FenceUploadError(f"fence item {seq} not read back")
        self.m.mav.mission_ack_send(sysid, compid, MAV_MISSION_ACCEPTED, MAV_MISSION_TYPE_FENCE)
        return out

    def param(self, name: str) -> float:
        for _ in range(RETRIES):
            self.m.mav.param_request_read_send(*self.target, name.encode(), -1)
            msg = self._param_value(name)
            if msg is not None:
                return float(msg.param_value)
        raise FenceUploadError(f"parameter {name} not read")

    def set_param(self, name: str, value: float) -> float:
        """PARAM_SET, then the value the autopilot confirms in PARAM_VALUE."""
        for _ in range(RETRIES):
            self.m.mav.param_set_send(*self.target, name.encode(), float(value), MAV_PARAM_TYPE_REAL32)
            msg = self._param_value(name)
            if msg is not None:
                return float(msg.param_value)
        raise FenceUploadError(f"parameter {name} not confirmed")

    def enable(self, action: int) -> dict[str, float]:
        """FENCE_TYPE gains the polygon bit (its other bits kept), FENCE_ACTION = action, FENCE_ENABLE = 1; the
        values the autopilot confirms."""
        kind = int(self.param("FENCE_TYPE")) | FENCE_TYPE_POLYGON
        return {"FENCE_TYPE": self.set_param("FENCE_TYPE", kind),
                "FENCE_ACTION": self.set_param("FENCE_ACTION", action),
                "FENCE_ENABLE": self.set_param("FENCE_ENABLE", 1)}

"""The autopilot's address is pinned (`rssiloc ingest --accept-commands`; no I/O).

Entry: `AddressPins.admit(msg, sender)` (None, or the rejection reason) and `send_to(sysid, compid)`.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

from typing import Any

from rssiloc.services.ingest.autopilot import is_autopilot

GUARDED = ("MISSION_ACK", "COMMAND_ACK")  # answers that end a command: only from the autopilot's own address


class AddressPins:
    """Where each autopilot may be heard from, and where its commands go. `given`: the --autopilot-address (None:
    the first address heard); `may_move`: a heartbeat from another address moves the pin (a signed link, or
    --autopilot-may-move)."""

    def __init__(self, given: Any = None, may_move: bool = False) -> None:
        self.given = given
        self.may_move = may_move
        # bounded without eviction (an evicted pin could be taken by a stranger): an autopilot is component 1, so at
        # most 255 systems
        self._pins: dict[tuple[int, int], Any] = {}
        self.moves = 0

    def admit(self, msg: Any, sender: Any) -> str | None:
        """None when the decoded message `msg` (pymavlink) from `sender` may steer commanding (or steers nothing),
        else the rejection reason."""
        kind = msg.get_type()
        ids = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        if kind == "HEARTBEAT":
            if not is_autopilot(ids[1], int(msg.type), int(msg.autopilot)):
                return None
            if ids not in self._pins:
                self._pin(ids, self.given if self.given is not None else sender)
        elif kind not in GUARDED or ids not in self._pins:
            return None
        if self._pins[ids] == sender:
            return None
        if kind == "HEARTBEAT" and self.may_move:
            self._pin(ids, sender)
            self.moves += 1
            return None
        return "autopilot_address"

    def _pin(self, ids: tuple[int, int], sender: Any) -> None:
        self._pins[ids] = sender

    def send_to(self, sysid: int, compid: int) -> Any:
        """Where an autopilot's commands go: its pinned address (None: none yet, or a stream)."""
        return self._pins.get((sysid, compid))

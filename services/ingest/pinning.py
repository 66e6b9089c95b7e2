"""The autopilot's address is pinned (`rssiloc ingest --accept-commands`; no I/O).

On UDP every datagram says where it came from, and anyone who can reach ingest's port can send the autopilot's own
HEARTBEAT (same system and component ids). Ingest used to send each command to wherever the newest heartbeat came
from, and took its mode from any of them: a stranger's heartbeat took the next MISSION_ITEM_INT, a forged GUIDED
after the pilot's switch to LOITER let a command through. Now:

- the first autopilot HEARTBEAT (autopilot.is_autopilot) of each (system, component) pins the address it came from,
  or `--autopilot-address HOST:PORT` when given (then not even the first heartbeat may come from elsewhere);
- a HEARTBEAT, MISSION_ACK or COMMAND_ACK of that autopilot from any other address is dropped before it is decoded
  into a mode or an answer (`rejected_autopilot_address`), unless the link is signed (`--signing-key`: every frame
  ingest decodes then carries a verified MAVLink 2 signature, and unsigned ones never get this far, so only signed
  heartbeats count for mode) or `--autopilot-may-move` is given: then the pin moves (`autopilot_moves`);
- commands go to the pinned address.
Streams (TCP, serial) have one peer and no address (None): the pin is None and never moves.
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

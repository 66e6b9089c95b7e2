"""The mission upload's protocol (services/runtime/geo/fence_upload.py) against a scripted autopilot speaking real
pymavlink frames: ArduPilot's MISSION_ACK INVALID_SEQUENCE for a duplicate item is not the end of the transfer (a
bench_sitl run on a loaded machine died of it); a real refusal still ends it with the autopilot's answer."""

from __future__ import annotations

from collections import deque
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

from rssiloc.services.runtime.geo.fence_items import FenceItem
from rssiloc.services.runtime.geo.fence_upload import MAV_MISSION_INVALID_SEQUENCE, FenceLink, FenceUploadError

pytestmark = pytest.mark.timeout(30)
ITEMS = [FenceItem(16, 0, 357280000 + k, -786970000 - k, 40.0, 3) for k in range(4)]


class ScriptedAutopilot:
    """System 1 answering the upload as `script` says: script(seq of the item just received, or -1 for the
    MISSION_COUNT) -> the frames it sends back (real MAVLink bytes, parsed as a ground station parses them)."""

    def __init__(self, script: Any) -> None:
        self.script = script
        self.inbox: deque[Any] = deque()
        self.items: list[int] = []
        self.out = mav2.MAVLink(None, srcSystem=1, srcComponent=1)  # the autopilot's encoder
        self.parser = mav2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav = self  # what FenceLink sends through: m.mav.<message>_send

    def _answer(self, seq: int) -> None:
        for msg in self.script(seq, self):
            for parsed in self.parser.parse_buffer(msg.pack(self.out)) or []:
                self.inbox.append(parsed)

    def mission_count_send(self, sysid: int, compid: int, count: int, mission_type: int) -> None:
        self._answer(-1)

    def mission_item_int_send(self, sysid: int, compid: int, seq: int, *rest: Any) -> None:
        self.items.append(seq)
        self._answer(seq)

    def recv_match(self, type: list[str], blocking: bool, timeout: float) -> Any:  # pymavlink's names
        while self.inbox:
            msg = self.inbox.popleft()
            if msg.get_type() in type:
                return msg
        return None


def request(seq: int) -> Any:
    return mav2.MAVLink_mission_request_int_message(255, 190, seq, 0)


def ack(result: int) -> Any:
    return mav2.MAVLink_mission_ack_message(255, 190, result, 0)


def test_an_invalid_sequence_ack_for_a_duplicate_item_lets_the_transfer_go_on() -> None:
    """Item 1 is asked for twice (ArduPilot re-requests when ours is late), so one copy arrives unexpected: it says
    INVALID_SEQUENCE and asks for item 2; the upload goes on to the final ACCEPTED."""

    def script(seq: int, ap: ScriptedAutopilot) -> list[Any]:
        if seq == -1:
            return [request(0)]
        if seq == 0:
            return [request(1), request(1)]  # the re-request crossed our first copy
        if seq == 1 and ap.items.count(1) == 2:
            return [ack(MAV_MISSION_INVALID_SEQUENCE)]  # the second copy: not expected any more
        if seq + 1 < len(ITEMS):
            return [request(seq + 1)]
        return [ack(0)]

    ap = ScriptedAutopilot(script)
    FenceLink(ap, 1, 1, timeout_s=0.5).upload(ITEMS, mission_type=0)
    assert ap.items == [0, 1, 1, 2, 3]


@pytest.mark.parametrize("result", [MAV_MISSION_INVALID_SEQUENCE, 14])
def test_a_refusal_ends_the_upload_with_the_autopilots_answer(result: int) -> None:
    """Before any item (INVALID_SEQUENCE to the count itself) or a denial at any time: a FenceUploadError naming it."""

    def script(seq: int, ap: ScriptedAutopilot) -> list[Any]:
        return [ack(result)] if seq == -1 or result != MAV_MISSION_INVALID_SEQUENCE else [request(seq + 1)]

    with pytest.raises(FenceUploadError, match=f"MISSION_ACK type {result}"):
        FenceLink(ScriptedAutopilot(script), 1, 1, timeout_s=0.5).upload(ITEMS, mission_type=0)

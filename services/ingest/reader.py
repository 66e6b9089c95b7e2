"""Bytes -> CRC-checked, signature-checked, decoded MAVLink messages of the kinds ingest uses.

Entry: `MessageReader.unit(datagram)`, `feed(stream bytes)`, `flush()` -> decoded messages; no frame raises.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

from typing import Any

from rssiloc.services.ingest.framing import Frame, Framer
from rssiloc.services.ingest.signing import SignatureChecker
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect


class MessageReader:
    """Turns datagrams/records (`unit`) or stream bytes (`feed`) into decoded pymavlink messages."""

    def __init__(self, counters: Counters, checker: SignatureChecker | None = None) -> None:
        mod = mavlink_dialect.load()
        self.counters = counters
        self.checker = checker
        self._mav = mod.MAVLink(None)
        crc_extra = {msgid: cls.crc_extra for msgid, cls in mod.mavlink_map.items()}
        x25 = mod.x25crc
        self.framer = Framer(crc_extra, lambda b: int(x25(b).crc), counters.reject)
        self.rssi_scan_id = int(mod.MAVLINK_MSG_ID_RSSI_SCAN)
        self.wanted = {self.rssi_scan_id, int(mod.MAVLINK_MSG_ID_GLOBAL_POSITION_INT),
                       int(mod.MAVLINK_MSG_ID_SYSTEM_TIME), int(mod.MAVLINK_MSG_ID_ATTITUDE),
                       int(mod.MAVLINK_MSG_ID_HEARTBEAT), int(mod.MAVLINK_MSG_ID_MISSION_ACK),
                       int(mod.MAVLINK_MSG_ID_COMMAND_ACK)}

    def unit(self, data: bytes) -> list[Any]:
        try:
            frames = self.framer.unit(data)
        except Exception as exc:
            self.counters.reject("internal_error", f"framing a {len(data)}-byte unit: {type(exc).__name__}: {exc}")
            return []
        return self._decode(frames)

    def feed(self, data: bytes) -> list[Any]:
        try:
            frames = self.framer.feed(data)
        except Exception as exc:
            self.counters.reject("internal_error", f"framing {len(data)} stream bytes: {type(exc).__name__}: {exc}")
            self.framer.reset()
            return []
        return self._decode(frames)

    def flush(self) -> list[Any]:
        """A stream went quiet: decode what its pending tail holds."""
        try:
            frames = self.framer.flush()
        except Exception as exc:
            self.counters.reject("internal_error", f"framing a stream tail: {type(exc).__name__}: {exc}")
            return []
        return self._decode(frames)

    def _decode(self, frames: list[Frame]) -> list[Any]:
        out: list[Any] = []
        add = self.counters.add
        for f in frames:
            add("frames")
            if not f.known:
                add("frames_unknown")
                continue
            if f.msgid not in self.wanted:
                add("frames_other")
                continue
            if self.checker is not None:
                if f.signed:
                    reason = self.checker.check(f.data, f.sysid, f.compid)
                    if reason:
                        self.counters.reject(reason, f"msgid {f.msgid} from {f.sysid}/{f.compid}")
                        continue
                else:
                    self.counters.reject("unsigned", f"msgid {f.msgid} from {f.sysid}/{f.compid}")
                    continue
            try:
                out.append(self._mav.decode(bytearray(f.data)))
            except Exception as exc:
                self.counters.reject("decode_error", f"msgid {f.msgid}: {type(exc).__name__}: {exc}")
        return out

"""Bytes -> CRC-checked, signature-checked, decoded MAVLink messages of the kinds ingest uses.

Framing is `framing.Framer`; decoding is pymavlink's generated dialect (`MAVLink.decode` of one verified frame).
Only RSSI_SCAN, GLOBAL_POSITION_INT, SYSTEM_TIME and ATTITUDE are decoded; every other frame is counted (`frames_other`,
`frames_unknown` for ids the dialect does not know) and dropped without the cost of decoding it.

Signing (`checker` given): an RSSI_SCAN must be signed with the key (`rejected_unsigned` otherwise); a signed frame
of any kind whose signature is wrong is rejected (`rejected_bad_signature`, `rejected_replayed`). Unsigned frames of
the other kinds are accepted, because autopilots commonly sign nothing while the RF sensor signs its scans.
"""

from __future__ import annotations

from typing import Any

from services.ingest.framing import Frame, Framer
from services.ingest.signing import SignatureChecker
from services.runtime import mavlink_dialect
from services.runtime.counters import Counters


class MessageReader:
    """Turns datagrams/records (`unit`) or stream bytes (`feed`) into decoded pymavlink messages."""

    def __init__(self, counters: Counters, checker: SignatureChecker | None = None) -> None:
        mod = mavlink_dialect.load()
        self.counters = counters
        self.checker = checker
        self._mav = mod.MAVLink(None)
        self._error = mod.MAVError
        crc_extra = {msgid: cls.crc_extra for msgid, cls in mod.mavlink_map.items()}
        x25 = mod.x25crc
        self.framer = Framer(crc_extra, lambda b: int(x25(b).crc), counters.reject)
        self.rssi_scan_id = int(mod.MAVLINK_MSG_ID_RSSI_SCAN)
        self.wanted = {self.rssi_scan_id, int(mod.MAVLINK_MSG_ID_GLOBAL_POSITION_INT),
                       int(mod.MAVLINK_MSG_ID_SYSTEM_TIME), int(mod.MAVLINK_MSG_ID_ATTITUDE)}

    def unit(self, data: bytes) -> list[Any]:
        return self._decode(self.framer.unit(data))

    def feed(self, data: bytes) -> list[Any]:
        return self._decode(self.framer.feed(data))

    def flush(self) -> list[Any]:
        """A stream went quiet: decode what its pending tail holds."""
        return self._decode(self.framer.flush())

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
                elif f.msgid == self.rssi_scan_id:
                    self.counters.reject("unsigned", f"RSSI_SCAN from {f.sysid}/{f.compid}")
                    continue
            try:
                out.append(self._mav.decode(bytearray(f.data)))
            except self._error as exc:
                self.counters.reject("decode_error", f"msgid {f.msgid}: {exc}")
        return out

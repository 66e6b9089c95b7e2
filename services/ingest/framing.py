"""MAVLink framing that never lets one bad byte cost a good frame.

Entry: `Framer.unit(datagram)`, `feed(stream bytes)`, `flush()` -> `Frame`s; a frame is accepted on its CRC.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import NamedTuple

STX_V1 = 0xFE
STX_V2 = 0xFD
HEADER_V1 = 6  # stx, len, seq, sysid, compid, msgid
HEADER_V2 = 10  # stx, len, incompat, compat, seq, sysid, compid, msgid(3)
CRC_LEN = 2
SIGNATURE_LEN = 13  # link id, 6-byte timestamp, 6-byte signature
IFLAG_SIGNED = 0x01
MAX_FRAME = HEADER_V2 + 255 + CRC_LEN + SIGNATURE_LEN  # the longest frame there is, bytes

RejectFn = Callable[[str, str], None]
CrcFn = Callable[[bytes], int]

_U16 = struct.Struct("<H")


@dataclass(frozen=True, slots=True)
class Frame:
    """One complete MAVLink frame as received: `data` is the whole frame (header to signature), bytes."""

    data: bytes
    msgid: int
    sysid: int
    compid: int
    version: int  # 1 or 2
    signed: bool
    known: bool  # the dialect knows msgid, so the CRC was checked


def _next_start(buf: bytes, i: int) -> int:
    a = buf.find(STX_V2, i)
    b = buf.find(STX_V1, i)
    if a < 0:
        return b
    if b < 0:
        return a
    return min(a, b)


class _Header(NamedTuple):
    """What the header of a frame says (its lengths in bytes, its ids); `incompat` is 0 for MAVLink 1. A tuple: one
    is made for every start byte read."""

    size: int  # the header's own bytes
    plen: int  # payload bytes
    msgid: int
    sysid: int
    compid: int
    version: int  # 1 or 2
    incompat: int
    signed: bool
    total: int  # the whole frame, header to signature, bytes

    def frame(self, data: bytes, known: bool) -> Frame:
        return Frame(data, self.msgid, self.sysid, self.compid, self.version, self.signed, known=known)


def _header_at(buf: bytes, j: int) -> _Header | None:
    """The header of the frame whose start byte is at j, or None when buf ends inside it."""
    if buf[j] == STX_V1:
        if len(buf) - j < HEADER_V1:
            return None
        plen = buf[j + 1]
        return _Header(HEADER_V1, plen, buf[j + 5], buf[j + 3], buf[j + 4], 1, 0, False, HEADER_V1 + plen + CRC_LEN)
    if len(buf) - j < HEADER_V2:
        return None
    plen, incompat = buf[j + 1], buf[j + 2]
    signed = bool(incompat & IFLAG_SIGNED)
    msgid = buf[j + 7] | (buf[j + 8] << 8) | (buf[j + 9] << 16)
    total = HEADER_V2 + plen + CRC_LEN + (SIGNATURE_LEN if signed else 0)
    return _Header(HEADER_V2, plen, msgid, buf[j + 5], buf[j + 6], 2, incompat, signed, total)


class Framer:
    """Split bytes into CRC-checked MAVLink frames; every rejected byte run is reported through `reject`.

    `crc_extra` maps message id -> CRC_EXTRA (from the generated dialect); `crc` computes the X.25 CRC of bytes.
    Rejection reasons: `garbage` (bytes that are no frame), `bad_crc`, `truncated` (a unit ended inside a frame).
    """

    def __init__(self, crc_extra: Mapping[int, int], crc: CrcFn, reject: RejectFn) -> None:
        self._crc_extra = dict(crc_extra)
        self._crc = crc
        self._reject = reject
        self._tail = b""

    def unit(self, data: bytes) -> list[Frame]:
        """Frames of one self-contained unit (a UDP datagram, a .tlog record); nothing carries over."""
        frames, rest = self._scan(bytes(data), final=True)
        del rest
        return frames

    def feed(self, data: bytes) -> list[Frame]:
        """Frames of a byte stream: an incomplete frame at the end waits for the next call."""
        frames, self._tail = self._scan(self._tail + bytes(data), final=False)
        return frames

    def flush(self) -> list[Frame]:
        """The stream went quiet: parse the pending tail as a unit. A start byte in noise that claimed a long
        frame then stops holding back the valid frames behind it (a real frame does not pause half-sent)."""
        tail, self._tail = self._tail, b""
        return self.unit(tail) if tail else []

    def reset(self) -> None:
        """Forget a pending stream tail (the link was closed and reopened); a non-empty tail is counted."""
        if self._tail:
            self._reject("truncated", f"{len(self._tail)} bytes pending when the link closed")
        self._tail = b""

    def _scan(self, buf: bytes, final: bool) -> tuple[list[Frame], bytes]:
        frames: list[Frame] = []
        n = len(buf)
        i = 0
        after_bad_crc = False  # the bytes right after a failed frame belong to that failure, not a new garbage run
        while i < n:
            j = _next_start(buf, i)
            if j < 0:
                if not after_bad_crc:
                    self._reject("garbage", f"{n - i} bytes without a start byte")
                return frames, b""
            if j > i and not after_bad_crc:
                self._reject("garbage", f"{j - i} bytes before a start byte")
            i = j
            step = self._frame_at(buf, j, final, frames)
            if step is None:
                break  # a stream: the rest waits for more bytes
            i, after_bad_crc = step
        if i >= n or final:
            return frames, b""
        return frames, buf[i:]

    def _frame_at(self, buf: bytes, j: int, final: bool, frames: list[Frame]) -> tuple[int, bool] | None:
        """Take the frame whose start byte is at j into `frames`, or reject it: where the search resumes and whether
        the bytes up to there belong to a rejection; None when a stream must wait for more bytes."""
        n = len(buf)
        head = _header_at(buf, j)
        if head is not None and head.incompat & ~IFLAG_SIGNED:
            self._reject("garbage", f"start byte with unknown incompat flags 0x{head.incompat:02x}")
            return j + 1, True
        if head is None or n - j < head.total:
            return self._truncated(j, n) if final else None
        end = j + head.total
        extra = self._crc_extra.get(head.msgid)
        if extra is None:
            return self._unknown_at(buf, j, head, final, frames)
        if not self._crc_matches(buf, j, head, extra):
            self._reject("bad_crc", f"msgid {head.msgid} from {head.sysid}/{head.compid}")
            return j + 1, True
        frames.append(head.frame(buf[j:end], known=True))
        return end, False

    def _unknown_at(self, buf: bytes, j: int, head: _Header, final: bool,
                    frames: list[Frame]) -> tuple[int, bool] | None:
        """A complete frame of an id the dialect does not know at j: passed on only on a boundary with no CRC-valid
        frame inside it (the module's docstring), else its start byte is noise."""
        n = len(buf)
        end = j + head.total
        if not final and n - end < MAX_FRAME:
            return None  # a stream: wait until every frame that may start inside this one can be checked
        if (end == n or buf[end] in (STX_V1, STX_V2)) and not self._verified_inside(buf, j + 1, end):
            frames.append(head.frame(buf[j:end], known=False))
            return end, False
        return j + 1, False

    def _crc_matches(self, buf: bytes, k: int, head: _Header, extra: int) -> bool:
        """The CRC of the complete frame at k (with its id's CRC_EXTRA) matches the one it carries."""
        crc_at = k + head.size + head.plen
        return self._crc(buf[k + 1:crc_at] + bytes((extra,))) == _U16.unpack_from(buf, crc_at)[0]

    def _verified_at(self, buf: bytes, k: int) -> bool:
        """A complete frame of a known id with a matching CRC starts at k."""
        head = _header_at(buf, k)
        if head is None or head.incompat & ~IFLAG_SIGNED:
            return False
        extra = self._crc_extra.get(head.msgid)
        if extra is None or len(buf) - k < head.total:
            return False
        return self._crc_matches(buf, k, head, extra)

    def _verified_inside(self, buf: bytes, start: int, end: int) -> bool:
        """A CRC-valid frame starts somewhere in buf[start:end] (so what spans it is no frame)."""
        k = _next_start(buf, start)
        while 0 <= k < end:
            if self._verified_at(buf, k):
                return True
            k = _next_start(buf, k + 1)
        return False

    def _truncated(self, j: int, n: int) -> tuple[int, bool]:
        """A unit ends inside what looks like a frame at j: it may be a start byte in garbage before a real frame,
        so count it and resume the search at the next byte (the skipped bytes belong to this rejection)."""
        self._reject("truncated", f"{n - j} bytes of an incomplete frame at the end of a unit")
        return j + 1, True

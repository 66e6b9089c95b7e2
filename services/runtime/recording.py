"""Reading rssiloc MCAP recordings safely: every chunk's CRC checked, a damaged chunk skipped, never a traceback.

Entry: `read_recording(path, key_filters)` (strict: raises RecordingError), `RecordingScan` (for recover).
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import json
import logging
import mmap
import struct
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import zenoh
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Schema

from rssiloc.schemas.messages import BY_NAME
from rssiloc.schemas.validation import MessageError, decode, jsonschema_of

log = logging.getLogger("rssiloc.recording")

MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_DATA_END = 0x02, 0x03, 0x04, 0x05, 0x06, 0x0F
OP_CHUNK_INDEX, OP_STATISTICS = 0x08, 0x0B
KNOWN_OPCODES = frozenset(range(0x01, 0x10))
CHUNK_LIMIT = 512 * 1024 * 1024  # bytes a chunk may decompress to (the recorder's are 256 kB): above, it is garbage
FOOTER_LEN = 1 + 8 + 20 + len(MAGIC)  # footer record (opcode, length, 8+8+4 bytes) and the closing magic
NOT_MCAP_HINT = "check the path (`rssiloc recover` salvages only a damaged MCAP)"
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, uncompressed crc, compression length


class RecordingError(ValueError):
    """A recording that cannot be read (whole): the message is one line naming the file and the next step.

    A ValueError, so the commands that catch OSError/ValueError around a load print it as it is."""


@dataclass
class ScanReport:
    """What the walk over a file found. Offsets are bytes from the start of the file."""

    messages: int = 0
    bad_chunks: int = 0  # chunks skipped: CRC mismatch, bad compression, records that do not parse
    skipped_bytes: int = 0  # garbage stepped over to reach the next valid chunk
    orphans: int = 0  # messages whose channel record was lost (they cannot be interpreted)
    missing_chunks: int = 0  # chunks the intact summary indexes that the walk never met
    missing_messages: int = 0  # an unchunked file: messages the intact summary counts that the walk never met
    truncated_at: int | None = None  # the file ends inside the record that starts here
    complete: bool = False  # data-end record, footer and closing magic present
    bad_summary: bool = False  # the summary section fails its CRC (the index other tools use is broken)
    problems: list[str] = field(default_factory=list)  # the first few, for a log line

    @property
    def damaged(self) -> bool:
        return bool(self.bad_chunks or self.skipped_bytes or self.orphans or self.missing_chunks
                    or self.missing_messages or self.bad_summary or not self.complete)

    def summary(self) -> str:
        parts = []
        if self.bad_chunks:
            parts.append(f"{self.bad_chunks} corrupted chunk(s) skipped")
        if self.skipped_bytes:
            parts.append(f"{self.skipped_bytes} bytes of garbage skipped")
        if self.orphans:
            parts.append(f"{self.orphans} messages without a channel record")
        if self.missing_chunks:
            parts.append(f"{self.missing_chunks} chunk(s) the summary indexes not found")
        if self.missing_messages:
            parts.append(f"{self.missing_messages} messages the summary counts not found")
        if self.bad_summary:
            parts.append("summary section corrupted")
        if self.truncated_at is not None:
            parts.append(f"truncated at byte {self.truncated_at}")
        elif not self.complete:
            parts.append("no footer (the recorder did not finish it)")
        return ", ".join(parts) or "intact"

    def _problem(self, text: str) -> None:
        if len(self.problems) < 20:
            self.problems.append(text)


def _u64(buf: Any, pos: int) -> int:
    return int(struct.unpack_from("<Q", buf, pos)[0])


def _parse_chunk(mm: Any, pos: int, end: int) -> tuple[bytes, str] | str:
    """The decompressed records of the chunk whose body is mm[pos:end] (CRC checked), or why it is bad."""
    if end - pos < _CHUNK_HEAD.size:
        return "chunk header cut short"
    _start, _stop, size, crc, clen = _CHUNK_HEAD.unpack_from(mm, pos)
    p = pos + _CHUNK_HEAD.size
    if clen > 8 or p + clen + 8 > end:
        return "bad compression field"
    compression = bytes(mm[p:p + clen])
    p += clen
    dlen = _u64(mm, p)
    p += 8
    if p + dlen > end or size > CHUNK_LIMIT:
        return "bad chunk lengths"
    data = mm[p:p + dlen]
    try:
        if compression == b"zstd":
            records = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        elif compression == b"lz4":
            import lz4.frame  # the recorder writes zstd; other writers may use lz4

            records = lz4.frame.decompress(data)
        elif compression == b"":
            records = bytes(data)
        else:
            return f"unknown compression {compression!r}"
    except Exception as exc:  # zstd/lz4 errors have no common base
        return f"does not decompress ({exc})"
    if len(records) != size:
        return f"decompressed to {len(records)} bytes, not {size}"
    if crc and zlib.crc32(records) != crc:
        return "CRC mismatch"
    return records, compression.decode()


def _split_records(data: bytes | Any, start: int, end: int) -> list[tuple[int, int, int]] | None:
    """(opcode, body start, body end) of every record in data[start:end], or None when the lengths do not add up."""
    out = []
    pos = start
    while pos < end:
        if end - pos < 9:
            return None
        op = data[pos]
        length = _u64(data, pos + 1)
        body = pos + 9
        if body + length > end:
            return None
        out.append((op, body, body + length))
        pos = body + length
    return out


class RecordingScan:
    """One walk over an MCAP file: `messages()` yields (schema, channel, log_time, publish_time, sequence, data) of
    every intact message; `report` tells what was skipped. Raises RecordingError only when the file is not an MCAP
    at all (no magic) or cannot be opened."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.report = ScanReport()
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self._chunked = False  # a chunk was seen: messages outside chunks are then not trusted
        # what an intact summary says the data section holds: a record whose opcode byte flipped to another known
        # record's (a chunk read as a message index, a data-end) keeps its length, so only this shows it is gone
        self._indexed_chunks: set[int] = set()  # chunk_start_offset of every chunk index
        self._counted_messages: int | None = None  # the statistics record's message_count
        self._seen_chunks: set[int] = set()
        self._summary_start: int | None = None  # where an intact footer says the summary starts (after data end)

    def _fail(self, why: str) -> RecordingError:
        return RecordingError(f"{self.path}: {why}")

    def messages(self) -> Iterator[tuple[Schema | None, Channel, int, int, int, bytes]]:
        try:
            stream = open(self.path, "rb")  # noqa: SIM115 - closed below
        except OSError as exc:
            raise self._fail(f"cannot open: {exc.strerror}") from None
        with stream:
            head = stream.read(len(MAGIC))
            if not head:
                raise self._fail("empty file (zero bytes), not an MCAP recording; " + NOT_MCAP_HINT)
            if head != MAGIC:
                raise self._fail("not an MCAP recording (no MCAP magic at the start); " + NOT_MCAP_HINT)
            size = stream.seek(0, 2)
            with mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) as mm:
                self._read_summary(mm, size)
                yield from self._walk(mm, size)
                self._account()

    def _read_summary(self, mm: Any, size: int) -> None:
        """Schemas and channels of the summary section, when the footer and the summary's CRC are valid."""
        if size < len(MAGIC) + FOOTER_LEN or mm[size - len(MAGIC):size] != MAGIC:
            return
        foot = size - FOOTER_LEN
        if mm[foot] != OP_FOOTER or _u64(mm, foot + 1) != 20:
            return
        start, _offsets = struct.unpack_from("<QQ", mm, foot + 9)
        (crc,) = struct.unpack_from("<I", mm, foot + 25)
        if not len(MAGIC) <= start <= foot:
            return
        if start == 0:
            return
        if crc and zlib.crc32(mm[start:foot + 25]) != crc:
            self.report.bad_summary = True  # not trusted: the chunks are read all the same
            return
        self._summary_start = start
        for op, body, end in _split_records(mm, start, foot) or []:
            if op == OP_CHUNK_INDEX and end - body >= 24:
                self._indexed_chunks.add(_u64(mm, body + 16))  # after message start and end time
            elif op == OP_STATISTICS and end - body >= 8:
                self._counted_messages = _u64(mm, body)
            else:
                self._define(op, mm[body:end])

    def _account(self) -> None:
        """After the walk: chunks (unchunked: messages) the summary lists that the walk did not meet."""
        rep = self.report
        missing = sorted(self._indexed_chunks - self._seen_chunks)
        if missing:
            rep.missing_chunks = len(missing)
            rep._problem(f"byte {missing[0]}: chunk listed in the summary not found ({len(missing)} in all)")
        elif not self._chunked and self._counted_messages is not None:
            lost = self._counted_messages - rep.messages - rep.orphans
            if lost > 0:
                rep.missing_messages = lost
                rep._problem(f"{lost} of the {self._counted_messages} messages the summary counts not found")

    def _define(self, op: int, body: bytes) -> bool:
        """Take a schema or channel record; False when it does not parse."""
        try:
            if op == OP_SCHEMA:
                schema = Schema.read(ReadDataStream(BytesIO(body)))
                self.schemas.setdefault(schema.id, schema)
            elif op == OP_CHANNEL:
                channel = Channel.read(ReadDataStream(BytesIO(body)))
                self.channels.setdefault(channel.id, channel)
        except Exception:  # struct.error, EndOfFile, UnicodeDecodeError: a record that cannot be trusted
            return False
        return True

    def _valid_chunk_at(self, mm: Any, pos: int, size: int) -> bool:
        if pos + 9 > size or mm[pos] != OP_CHUNK:
            return False
        end = pos + 9 + _u64(mm, pos + 1)
        return end <= size and not isinstance(_parse_chunk(mm, pos + 9, end), str)

    def _resync(self, mm: Any, start: int, size: int) -> int | None:
        """Offset of the next chunk record at or after `start` that parses and passes its CRC, or None."""
        pos = start
        while (pos := mm.find(b"\x06", pos, size)) >= 0:
            if self._valid_chunk_at(mm, pos, size):
                return pos
            pos += 1
        return None

    def _skip_to(self, mm: Any, bad: int, size: int, why: str) -> int | None:
        """After a bad record at `bad`: where reading resumes, counting what is stepped over."""
        nxt = self._resync(mm, bad + 1, size)
        if nxt is None:
            self.report.truncated_at = bad
            self.report._problem(f"byte {bad}: {why}; nothing readable after it")
            return None
        self.report._problem(f"byte {bad}: {why}; resumed at byte {nxt}")
        return nxt

    def _after_bad_chunk(self, mm: Any, pos: int, end: int, size: int, why: str) -> int | None:
        """Where reading resumes after the corrupted chunk at pos (its record ends at `end` if its length is
        intact), counting it; None when nothing readable follows."""
        self.report.bad_chunks += 1
        log.debug("%s: corrupted chunk at byte %d (%s): skipped", self.path, pos, why)
        if self._valid_chunk_at(mm, end, size) or (end < size and mm[end] in (0x07, OP_DATA_END)):
            self.report._problem(f"byte {pos}: corrupted chunk ({why}) skipped")
            return end  # its length was intact: go on right after it
        return self._skip_to(mm, pos, size, f"corrupted chunk ({why})")

    def _walk(self, mm: Any, size: int) -> Iterator[tuple[Schema | None, Channel, int, int, int, bytes]]:
        rep = self.report
        pos = len(MAGIC)
        while pos < size:
            op = mm[pos]
            if op == OP_CHUNK:
                self._seen_chunks.add(pos)
            length = _u64(mm, pos + 1) if pos + 9 <= size else None
            end = pos + 9 + length if length is not None else size + 1
            if op not in KNOWN_OPCODES or end > size:
                # garbage, or a record cut short: a crash's tail unless a valid chunk follows
                why = "record cut short" if op in KNOWN_OPCODES else f"unknown record opcode {op:#x}"
                nxt = self._skip_to(mm, pos, size, why)
                if nxt is None:
                    return
                if op == OP_CHUNK:  # a chunk whose length is garbage, yet more chunks follow: a corrupted chunk
                    rep.bad_chunks += 1
                    log.debug("%s: corrupted chunk at byte %d (bad length): skipped", self.path, pos)
                else:
                    rep.skipped_bytes += nxt - pos
                pos = nxt
                continue
            body = pos + 9
            if op == OP_CHUNK:
                self._chunked = True
                parsed = _parse_chunk(mm, body, end)
                rows = self._chunk_messages(parsed[0]) if not isinstance(parsed, str) else parsed
                if isinstance(rows, str):
                    nxt = self._after_bad_chunk(mm, pos, end, size, rows)
                    if nxt is None:
                        return
                    pos = nxt
                    continue
                yield from rows
            elif op in (OP_SCHEMA, OP_CHANNEL):
                self._define(op, bytes(mm[body:end]))
            elif op == OP_MESSAGE:
                if self._chunked:  # a file with chunks keeps its messages in them: a bare one here is garbage
                    nxt = self._skip_to(mm, pos, size, "message record outside the chunks")
                    if nxt is None:
                        return
                    rep.skipped_bytes += nxt - pos
                    pos = nxt
                    continue
                row = self._message(bytes(mm[body:end]))
                if row is not None:
                    yield row
            elif op == OP_DATA_END and self._summary_start is not None and end < self._summary_start:
                rep._problem(f"byte {pos}: a data-end record before the summary's start; read on")  # a flipped opcode
            elif op == OP_DATA_END:
                tail = size - FOOTER_LEN
                rep.complete = tail >= end and mm[tail] == OP_FOOTER and mm[size - len(MAGIC):size] == MAGIC
                return
            elif op == OP_FOOTER:
                rep.complete = mm[end:end + len(MAGIC)] == MAGIC
                return
            pos = end  # header, indexes, attachments, metadata: not needed to read the messages

    def _message(self, body: bytes) -> tuple[Schema | None, Channel, int, int, int, bytes] | None:
        if len(body) < _MESSAGE_HEAD.size:
            return None
        channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(body)
        channel = self.channels.get(channel_id)
        if channel is None:
            self.report.orphans += 1
            return None
        self.report.messages += 1
        schema = self.schemas.get(channel.schema_id) if channel.schema_id else None
        if schema is None and channel.schema_id:
            schema = self._rebuild_schema(channel)
        return (schema, channel, log_time, publish_time, sequence, body[_MESSAGE_HEAD.size:])

    def _rebuild_schema(self, channel: Channel) -> Schema | None:
        """The schema of a channel whose schema record was in a lost chunk, from the rssiloc message its Zenoh
        encoding names (`application/json;<Name>`: what the recorder wrote), or None."""
        name = channel.metadata.get("zenoh_encoding", "").partition("application/json;")[2]
        cls = BY_NAME.get(name)
        if cls is None:
            return None
        schema = Schema(id=channel.schema_id, name=name, encoding="jsonschema",
                        data=json.dumps(jsonschema_of(cls)).encode())
        self.schemas[channel.schema_id] = schema
        return schema

    def _chunk_messages(self, data: bytes) -> list[tuple[Schema | None, Channel, int, int, int, bytes]] | str:
        """The messages of one chunk, by log time, or why the chunk cannot be trusted (nothing of it is used)."""
        records = _split_records(data, 0, len(data))
        if records is None:
            return "record lengths do not add up"
        for op, body, end in records:
            if op in (OP_SCHEMA, OP_CHANNEL) and not self._define(op, data[body:end]):
                return "schema or channel record does not parse"
        rows = []
        for op, body, end in records:
            if op == OP_MESSAGE:
                row = self._message(data[body:end])
                if row is not None:
                    rows.append(row)
        rows.sort(key=lambda r: r[2])
        return rows


@dataclass(frozen=True, slots=True)
class Recorded:
    """One recorded message: its key, schema name (None for non-rssiloc payloads), raw payload and times (ns)."""

    key: str
    schema: str | None
    encoding: str
    payload: bytes
    publish_time: int
    log_time: int
    message_encoding: str = "json"  # the MCAP channel's declared message encoding

    def message(self) -> Any:
        """The decoded, validated message; MessageError for a payload that is not a known rssiloc message, or whose
        channel declares an encoding other than JSON (it is not parsed as JSON whatever its schema's name)."""
        if self.message_encoding != "json":
            raise MessageError(f"{self.key}: declared message encoding {self.message_encoding!r}, not json")
        cls = BY_NAME.get(self.schema or "")
        if cls is None:
            raise MessageError(f"{self.key}: no rssiloc schema ({self.schema!r})")
        return decode(cls, self.payload)


def recover_hint(path: Path) -> str:
    return f"run `rssiloc recover {path}` to salvage its intact chunks into a complete file"


def read_recording(path: Path, key_filters: Sequence[str] = ()) -> Iterator[Recorded]:
    """Messages of an MCAP file in the order recorded; with `key_filters`, only keys intersecting one of those key
    expressions. RecordingError (one line: the file, what is wrong, the next step) for a file that is not a readable
    recording, and after the last intact message of a damaged one."""
    selectors = [zenoh.KeyExpr(k) for k in key_filters]
    chosen: dict[str, bool] = {}
    scan = RecordingScan(path)
    for schema, channel, log_time, publish_time, _seq, data in scan.messages():
        take = chosen.get(channel.topic)
        if take is None:
            try:
                take = not selectors or any(s.intersects(zenoh.KeyExpr(channel.topic)) for s in selectors)
            except Exception:  # a topic that is not a key expression: not an rssiloc key
                take = False
            chosen[channel.topic] = take
        if take:
            encoding = channel.metadata.get("zenoh_encoding", "")
            name = schema.name if schema is not None else None
            yield Recorded(channel.topic, name, encoding, data, publish_time, log_time, channel.message_encoding)
    rep = scan.report
    if rep.messages == 0 and not rep.damaged:
        return  # a complete recording of nothing: empty, not broken
    if rep.messages == 0:
        raise RecordingError(f"{path}: no readable message ({rep.summary()}); not a usable recording")
    if rep.damaged:
        raise RecordingError(f"{path}: damaged recording ({rep.summary()}; {rep.messages} intact messages); "
                             + recover_hint(path))

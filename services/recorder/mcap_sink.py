"""Write Zenoh samples into MCAP files: one channel per key, the schema taken from the sample's encoding.

Entry: `McapSink.write(key, encoding, payload, log_time_ns)`, `write_map`, `flush`, `close`; times in ns.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import json
import logging
import stat
import struct
from pathlib import Path
from typing import IO

from mcap.data_stream import RecordBuilder
from mcap.records import Channel, Message, Schema
from mcap.writer import CompressionType, Writer

from rssiloc import __version__
from rssiloc.schemas.messages import BY_NAME
from rssiloc.schemas.validation import MessageError, check_shape, jsonschema_of
from rssiloc.services.runtime.foxglove.map import MapMessage

log = logging.getLogger(__name__)
PROFILE = "rssiloc"
U64 = 2**64
MAX_RECORD_BYTES = 16 * 1024 * 1024  # a payload larger than this is refused (the largest rssiloc message is ~60 kB)
MAX_CHANNELS = 65_535  # MCAP channel ids are 16 bits (0 is not used)


class RecordRejected(ValueError):
    """One message that cannot be recorded; `reason` is its counter name (rejected_<reason>)."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason


def free_path(path: Path) -> Path:
    """`path` if nothing exists there, else the first free `<stem>-N<suffix>` (N = 1, 2, ...)."""
    n = 0
    candidate = path
    while candidate.exists() or candidate.is_symlink():
        n += 1
        candidate = path.with_name(f"{path.stem}-{n}{path.suffix}")
    return candidate


def is_stream(path: Path) -> bool:
    """A character device or FIFO (e.g. /dev/full, a pipe): written as a stream, it holds no recording to lose."""
    try:
        mode = path.stat().st_mode
    except OSError:
        return False
    return stat.S_ISCHR(mode) or stat.S_ISFIFO(mode)


def schema_bytes(name: str) -> bytes:
    cls = BY_NAME.get(name)
    return json.dumps(jsonschema_of(cls) if cls is not None else {"title": name}).encode()


def source_time_ns(payload: bytes, fallback: int) -> int:
    """`t_ns` of a JSON payload when it is an int MCAP can hold ([0, 2^64)), else `fallback`: never raises (the
    payload's size and depth are checked before it is parsed)."""
    try:
        t = json.loads(check_shape(payload)).get("t_ns")
    except (MessageError, ValueError, AttributeError, UnicodeDecodeError, RecursionError, TypeError):
        return fallback
    return t if isinstance(t, int) and not isinstance(t, bool) and 0 <= t < U64 else fallback


def _packs(record: Message | Channel | Schema) -> None:
    """Pack `record` as the Writer will, into a scratch buffer: raises what the Writer would raise, before the file's
    chunk is touched."""
    record.write(RecordBuilder())


class McapSink:
    """An MCAP file being written, rotated to `<stem>-NNNN.mcap` when it exceeds `split_bytes` (0 = never).

    `path` taken (by a file, or in split mode by its first split file) -> the next free `<stem>-N` is the base."""

    def __init__(self, path: Path, split_bytes: int = 0, chunk_size: int = 256 * 1024) -> None:
        self.base = path
        if not is_stream(path):
            wanted = first = self._split_name(path, 0) if split_bytes else path
            n = 0
            while first.exists() or first.is_symlink():
                n += 1
                self.base = path.with_name(f"{path.stem}-{n}{path.suffix}")
                first = self._split_name(self.base, 0) if split_bytes else self.base
            if first != wanted:
                log.warning("%s exists: not touched; recording to %s instead", wanted, first)
        self.split_bytes = split_bytes
        self.chunk_size = chunk_size
        self.paths: list[Path] = []
        self.messages = 0
        self._stream: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._open_next()

    @staticmethod
    def _split_name(base: Path, index: int) -> Path:
        return base.with_name(f"{base.stem}-{index:04d}{base.suffix}")

    def _open_next(self) -> None:
        path = self._split_name(self.base, len(self.paths)) if self.split_bytes else self.base
        path.parent.mkdir(parents=True, exist_ok=True)
        if is_stream(path):
            self._stream = open(path, "wb")  # noqa: SIM115 - a device or pipe: nothing to overwrite
        else:
            while True:  # exclusive create: a file that appeared meanwhile is never truncated
                try:
                    self._stream = open(path, "xb")  # noqa: SIM115 - closed in _close_current()
                    break
                except FileExistsError:
                    taken, path = path, free_path(path)
                    log.warning("%s exists: not touched; recording to %s instead", taken, path)
        self._writer = Writer(self._stream, chunk_size=self.chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=f"rssiloc {__version__} recorder")
        self._writer.add_metadata("rssiloc", {"version": __version__})  # which software wrote this recording
        self._schemas.clear()
        self._channels.clear()
        self.paths.append(path)
        log.info("recording to %s", path)

    def _channel(self, key: str, encoding: str) -> int:
        assert self._writer is not None
        ident = (key, encoding)
        channel = self._channels.get(ident)
        if channel is None:
            if len(self._channels) >= MAX_CHANNELS:
                raise RecordRejected("too_many_channels", f"{key}: this file already has {MAX_CHANNELS} channels")
            prefix = "application/json;"
            metadata = {"zenoh_encoding": encoding}
            try:
                if encoding.startswith(prefix) and len(encoding) > len(prefix):
                    name = encoding[len(prefix):]
                    schema = self._schemas.get(name)
                    if schema is None:
                        data = schema_bytes(name)
                        _packs(Schema(id=len(self._schemas) + 1, name=name, encoding="jsonschema", data=data))
                        schema = self._writer.register_schema(name, "jsonschema", data)
                        self._schemas[name] = schema
                    _packs(Channel(id=1, topic=key, message_encoding="json", schema_id=schema, metadata=metadata))
                    channel = self._writer.register_channel(key, "json", schema, metadata)
                else:
                    message_encoding = encoding or "application/octet-stream"
                    _packs(Channel(id=1, topic=key, message_encoding=message_encoding, schema_id=0,
                                   metadata=metadata))
                    channel = self._writer.register_channel(key, message_encoding, 0, metadata)
            except (UnicodeError, ValueError, struct.error, OverflowError, TypeError) as exc:
                raise RecordRejected("unrecordable_channel", f"{key!r} ({encoding!r}): {exc}") from None
            self._channels[ident] = channel
        return channel

    def write(self, key: str, encoding: str, payload: bytes, log_time_ns: int) -> None:
        """Append one message, whole, or raise RecordRejected (nothing written) for one that cannot be."""
        assert self._writer is not None
        if not isinstance(payload, bytes | bytearray | memoryview):
            raise RecordRejected("unrecordable", f"{key!r}: payload is {type(payload).__name__}, not bytes")
        if len(payload) > MAX_RECORD_BYTES:
            raise RecordRejected("oversize", f"{key!r}: {len(payload)} bytes, more than {MAX_RECORD_BYTES}")
        if not (isinstance(log_time_ns, int) and not isinstance(log_time_ns, bool) and 0 <= log_time_ns < U64):
            raise RecordRejected("unrecordable", f"{key!r}: log time {log_time_ns!r} outside [0, 2^64)")
        channel = self._channel(key, encoding)
        publish = source_time_ns(payload, log_time_ns) if encoding.startswith("application/json") else log_time_ns
        data = bytes(payload)
        message = Message(channel_id=channel, log_time=log_time_ns, data=data, publish_time=publish, sequence=0)
        try:
            _packs(message)
        except (struct.error, OverflowError, TypeError, ValueError) as exc:
            raise RecordRejected("unrecordable", f"{key!r}: {exc}") from None
        self._writer.add_message(channel, log_time=log_time_ns, data=data, publish_time=publish)
        self.messages += 1
        if self.split_bytes and self._stream is not None and self._stream.tell() >= self.split_bytes:
            self._close_current()
            self._open_next()

    def write_map(self, msg: MapMessage, log_time_ns: int) -> None:
        """Append one derived map message (runtime.foxglove_map: foxglove.LocationFix / foxglove.GeoJSON in protobuf,
        rssiloc.RegionStats in JSON) on its own topic, whole, or raise RecordRejected (nothing written)."""
        assert self._writer is not None
        ident = (msg.topic, msg.schema.message_encoding)
        channel = self._channels.get(ident)
        if channel is None:
            if len(self._channels) >= MAX_CHANNELS:
                raise RecordRejected("too_many_channels", f"{msg.topic}: this file already has {MAX_CHANNELS} channels")
            schema = self._schemas.get(msg.schema.name)
            if schema is None:
                _packs(Schema(id=len(self._schemas) + 1, name=msg.schema.name, encoding=msg.schema.encoding,
                              data=msg.schema.data))
                schema = self._writer.register_schema(msg.schema.name, msg.schema.encoding, msg.schema.data)
                self._schemas[msg.schema.name] = schema
            channel = self._writer.register_channel(msg.topic, msg.schema.message_encoding, schema, {})
            self._channels[ident] = channel
        publish = msg.t_ns if 0 <= msg.t_ns < U64 else log_time_ns
        _packs(Message(channel_id=channel, log_time=log_time_ns, data=msg.data, publish_time=publish, sequence=0))
        self._writer.add_message(channel, log_time=log_time_ns, data=msg.data, publish_time=publish)
        self.messages += 1

    def flush(self) -> None:
        """Finish the chunk in progress and push it to the OS, so a crash loses at most what came after."""
        if self._writer is not None and self._stream is not None:
            self._writer.flush()

    def _close_current(self) -> None:
        if self._writer is not None:
            try:
                self._writer.finish()
            finally:
                if self._stream is not None:
                    self._stream.close()
                self._writer = None
                self._stream = None

    def close(self) -> None:
        self._close_current()

    def __enter__(self) -> McapSink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""Write Zenoh samples into MCAP files: one channel per key, the schema taken from the sample's encoding.

`application/json;<Name>` payloads get MCAP message encoding `json` and a `jsonschema` schema named <Name> whose data
is the JSON Schema of that rssiloc message (Foxglove and the `mcap` CLI read both). Other payloads are written with
no schema and their Zenoh encoding as the message encoding, so nothing on the bus is lost.

log_time is the receive time (this host's clock, what the recorder saw); publish_time is the message's own `t_ns`
(the source time), which replay uses to reproduce the live run.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import IO

from mcap.writer import CompressionType, Writer

from schemas.messages import BY_NAME
from schemas.validation import jsonschema_of

log = logging.getLogger(__name__)
PROFILE = "rssiloc"


def schema_bytes(name: str) -> bytes:
    cls = BY_NAME.get(name)
    return json.dumps(jsonschema_of(cls) if cls is not None else {"title": name}).encode()


def source_time_ns(payload: bytes, fallback: int) -> int:
    """`t_ns` of a JSON payload, or `fallback` when it has none."""
    try:
        t = json.loads(payload).get("t_ns")
    except (ValueError, AttributeError, UnicodeDecodeError):
        return fallback
    return t if isinstance(t, int) and not isinstance(t, bool) and t >= 0 else fallback


class McapSink:
    """An MCAP file being written, rotated to `<stem>-NNNN.mcap` when it exceeds `split_bytes` (0 = never)."""

    def __init__(self, path: Path, split_bytes: int = 0, chunk_size: int = 256 * 1024) -> None:
        self.base = path
        self.split_bytes = split_bytes
        self.chunk_size = chunk_size
        self.paths: list[Path] = []
        self.messages = 0
        self._stream: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._open_next()

    def _next_path(self) -> Path:
        if not self.split_bytes:
            return self.base
        return self.base.with_name(f"{self.base.stem}-{len(self.paths):04d}{self.base.suffix}")

    def _open_next(self) -> None:
        path = self._next_path()
        path.parent.mkdir(parents=True, exist_ok=True)
        self._stream = open(path, "wb")  # noqa: SIM115 - closed in _close_current()
        self._writer = Writer(self._stream, chunk_size=self.chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="rssiloc recorder")
        self._schemas.clear()
        self._channels.clear()
        self.paths.append(path)
        log.info("recording to %s", path)

    def _channel(self, key: str, encoding: str) -> int:
        assert self._writer is not None
        ident = (key, encoding)
        channel = self._channels.get(ident)
        if channel is None:
            prefix = "application/json;"
            if encoding.startswith(prefix) and len(encoding) > len(prefix):
                name = encoding[len(prefix):]
                schema = self._schemas.get(name)
                if schema is None:
                    schema = self._writer.register_schema(name, "jsonschema", schema_bytes(name))
                    self._schemas[name] = schema
                channel = self._writer.register_channel(key, "json", schema, {"zenoh_encoding": encoding})
            else:
                channel = self._writer.register_channel(key, encoding or "application/octet-stream", 0,
                                                        {"zenoh_encoding": encoding})
            self._channels[ident] = channel
        return channel

    def write(self, key: str, encoding: str, payload: bytes, log_time_ns: int) -> None:
        assert self._writer is not None
        channel = self._channel(key, encoding)
        publish = source_time_ns(payload, log_time_ns) if encoding.startswith("application/json") else log_time_ns
        self._writer.add_message(channel, log_time=log_time_ns, data=payload, publish_time=publish)
        self.messages += 1
        if self.split_bytes and self._stream is not None and self._stream.tell() >= self.split_bytes:
            self._close_current()
            self._open_next()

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

"""Reading rssiloc MCAP recordings: the messages in the order the recorder received them, decoded when asked.

Shared by replay, the offline estimator and the report, so that every reader of a recording sees the same thing.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh
from mcap.reader import make_reader

from schemas.messages import BY_NAME
from schemas.validation import MessageError, decode


@dataclass(frozen=True, slots=True)
class Recorded:
    """One recorded message: its key, schema name (None for non-rssiloc payloads), raw payload and times (ns)."""

    key: str
    schema: str | None
    encoding: str
    payload: bytes
    publish_time: int
    log_time: int

    def message(self) -> Any:
        """The decoded, validated message; MessageError for a payload that is not a known rssiloc message."""
        cls = BY_NAME.get(self.schema or "")
        if cls is None:
            raise MessageError(f"{self.key}: no rssiloc schema ({self.schema!r})")
        return decode(cls, self.payload)


def read_recording(path: Path, key_filters: Sequence[str] = ()) -> Iterator[Recorded]:
    """Messages of an MCAP file in log-time order (the order they were received); with `key_filters`, only keys
    intersecting one of those key expressions."""
    selectors = [zenoh.KeyExpr(k) for k in key_filters]
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if selectors and not any(s.intersects(zenoh.KeyExpr(channel.topic)) for s in selectors):
                continue
            encoding = channel.metadata.get("zenoh_encoding", "")
            name = schema.name if schema is not None else None
            yield Recorded(channel.topic, name, encoding, message.data, message.publish_time, message.log_time)

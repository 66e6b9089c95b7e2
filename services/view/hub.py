"""What `rssiloc view` does with one Zenoh sample, without Zenoh: validate it, forward it to Foxglove on its own
topic, and forward the map messages derived from it (runtime.foxglove_map).

Entry: `ViewHub.handle(key, encoding, payload)`. Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import json
import time
from collections import OrderedDict
from typing import Any

import foxglove

from rssiloc.schemas.messages import BY_NAME
from rssiloc.schemas.validation import MessageError, decode, jsonschema_of
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.bus.zenoh_bus import key_mismatch, schema_name
from rssiloc.services.runtime.foxglove.map import MapMessage, MapSchema, MapTopics
from rssiloc.services.view.map_state import MapState

# advertised to every client, so bounded: 8 vehicles x 4 channels x 2 sites x 4 methods of map and message topics and
# more; past it the topic published longest ago is closed (`evicted_topics`: a fleet's idle vehicles go first)
MAX_TOPICS = 2_000


class ViewHub:
    def __init__(self, context: foxglove.Context, counters: Counters, maps: MapTopics,
                 state: MapState | None = None) -> None:
        self.context = context
        self.counters = counters
        self.maps = maps
        self.state = state  # the browser map's, fed the same messages
        self._channels: OrderedDict[str, foxglove.Channel] = OrderedDict()  # least recently published first
        self._latest: dict[str, bytes] = {}
        self._schemas: dict[str, foxglove.Schema] = {}

    def _channel(self, topic: str, schema: foxglove.Schema, message_encoding: str) -> foxglove.Channel | None:
        channel = self._channels.get(topic)
        if channel is not None:
            self._channels.move_to_end(topic)
        else:
            if len(self._channels) >= MAX_TOPICS:
                idle, old = self._channels.popitem(last=False)
                old.close()  # unadvertised to every client
                self._latest.pop(idle, None)
                self.counters.add("evicted_topics")
            channel = self._channels[topic] = foxglove.Channel(
                topic, schema=schema, message_encoding=message_encoding, context=self.context)
        return channel

    def _rssiloc_schema(self, name: str) -> foxglove.Schema:
        schema = self._schemas.get(name)
        if schema is None:
            data = json.dumps(jsonschema_of(BY_NAME[name])).encode()
            schema = self._schemas[name] = foxglove.Schema(name=name, encoding="jsonschema", data=data)
        return schema

    def _map_schema(self, schema: MapSchema) -> foxglove.Schema:
        got = self._schemas.get(schema.name)
        if got is None:
            got = self._schemas[schema.name] = foxglove.Schema(name=schema.name, encoding=schema.encoding,
                                                               data=schema.data)
        return got

    def _log(self, channel: foxglove.Channel, topic: str, data: bytes, log_time: int) -> None:
        channel.log(data, log_time=log_time)
        self._latest[topic] = data

    def handle(self, key: str, encoding: str, payload: bytes, log_time: int | None = None) -> int:
        """Forward one sample and its map messages; the number of Foxglove messages sent."""
        name = schema_name(encoding)
        cls = BY_NAME.get(name or "")
        if cls is None or name is None:
            self.counters.add("ignored_unknown_schema")
            return 0
        try:
            msg: Any = decode(cls, payload)
            mismatch = key_mismatch(key, msg)
        except MessageError as exc:
            self.counters.reject("bad_message", f"{key}: {exc}")
            return 0
        if mismatch:
            self.counters.reject("key_mismatch", f"{key}: {mismatch}")
            return 0
        now = time.time_ns() if log_time is None else log_time
        sent = 0
        channel = self._channel(key, self._rssiloc_schema(name), "json")
        if channel is not None:
            self._log(channel, key, bytes(payload), now)
            sent += 1
        for out in self.maps.on_message(msg):
            sent += self.send_map(out, now)
        if self.state is not None:
            self.state.on_message(msg)
        self.counters.add("received")
        self.counters.add("sent", sent)
        return sent

    def send_map(self, out: MapMessage, log_time: int) -> int:
        channel = self._channel(out.topic, self._map_schema(out.schema), out.schema.message_encoding)
        if channel is None:
            return 0
        self._log(channel, out.topic, out.data, log_time)
        self.counters.add("sent_map")
        return 1

    def relog(self, topic: str) -> None:
        """Send the latest message of `topic` again (a client has just subscribed to it)."""
        channel, data = self._channels.get(topic), self._latest.get(topic)
        if channel is not None and data is not None:
            channel.log(data, log_time=time.time_ns())
            self.counters.add("resent_on_subscribe")

    @property
    def topics(self) -> int:
        return len(self._channels)

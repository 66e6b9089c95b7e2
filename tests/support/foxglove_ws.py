"""An independent Foxglove WebSocket client for the tests and the benchmark (no foxglove-sdk code on this side).

It speaks the protocol as Foxglove's spec (foxglove/ws-protocol) writes it: the WebSocket subprotocol is one the
client offers and the server picks (`foxglove.sdk.v1` from foxglove-sdk 0.30, `foxglove.websocket.v1` from older
servers); the server's text frames are JSON with an `op` (serverInfo first, then advertise / unadvertise); the
client subscribes with `{"op": "subscribe", "subscriptions": [{"id", "channelId"}]}`; message data arrives in
binary frames: opcode 0x01, uint32 LE subscription id, uint64 LE log time (ns), payload. Payloads are decoded from
what the channel advertised: `json` as JSON, `protobuf` with the protobuf package from the advertised schema (a
base64 FileDescriptorSet), never from a copy of the schema on this side.
"""

from __future__ import annotations

import base64
import contextlib
import json
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
OP_MESSAGE_DATA = 0x01
CLOSE_TIMEOUT_S = 0.5  # measured: closing against foxglove-sdk 0.30.3 took websockets' whole default 10 s
_HEAD = struct.Struct("<BIQ")


@dataclass(frozen=True)
class Received:
    topic: str
    schema_name: str
    log_time_ns: int
    recv_ns: int  # this client's wall clock when the frame arrived
    data: bytes
    decoded: Any  # a dict (JSON) or the protobuf message (protobuf)


class FoxgloveClient:
    def __init__(self, url: str, open_timeout: float = 10.0, subprotocols: list[str] = SUBPROTOCOLS) -> None:
        """Connect offering `subprotocols` (default both names, the current first)."""
        self._stack = contextlib.ExitStack()  # websockets >= 17.1 wants connect() entered as a context manager
        self.ws: ClientConnection = self._stack.enter_context(connect(
            url, subprotocols=[Subprotocol(p) for p in subprotocols], open_timeout=open_timeout, max_size=None,
            close_timeout=CLOSE_TIMEOUT_S))
        self.subprotocol = self.ws.subprotocol
        self.server_info: dict[str, Any] = {}
        self.channels: dict[int, dict[str, Any]] = {}  # channel id -> its advertisement
        self._subs: dict[int, int] = {}  # subscription id -> channel id
        self._by_channel: dict[int, int] = {}
        self._decoders: dict[int, Callable[[bytes], Any]] = {}
        self._next_sub = 1
        first = json.loads(self.ws.recv(timeout=open_timeout))
        if first.get("op") != "serverInfo":
            raise AssertionError(f"the first frame is not serverInfo: {first}")
        self.server_info = first

    def close(self) -> None:
        self._stack.close()

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- protocol ------------------------------------------------------------------------------------------------
    def _on_text(self, frame: str) -> None:
        doc = json.loads(frame)
        if doc.get("op") == "advertise":
            for ch in doc["channels"]:
                self.channels[int(ch["id"])] = ch
        elif doc.get("op") == "unadvertise":
            for cid in doc["channelIds"]:
                self.channels.pop(int(cid), None)

    def subscribe(self, channel_ids: list[int]) -> None:
        subs = []
        for cid in channel_ids:
            if cid in self._by_channel:
                continue
            sid = self._next_sub
            self._next_sub += 1
            self._subs[sid] = cid
            self._by_channel[cid] = sid
            subs.append({"id": sid, "channelId": cid})
        if subs:
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def _decoder(self, cid: int) -> Callable[[bytes], Any]:
        dec = self._decoders.get(cid)
        if dec is None:
            ch = self.channels[cid]
            if ch["encoding"] == "json":
                dec = json.loads
            elif ch["encoding"] == "protobuf":
                fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(ch["schema"]))
                pool = descriptor_pool.DescriptorPool()
                for fd in fds.file:
                    pool.Add(fd)
                cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(ch["schemaName"]))

                def dec(data: bytes, cls: Any = cls) -> Any:
                    return cls.FromString(data)
            else:
                raise AssertionError(f"unexpected encoding {ch['encoding']!r} on {ch['topic']}")
            self._decoders[cid] = dec
        return dec

    def poll(self, timeout: float) -> Received | None:
        """The next message-data frame within `timeout` s (advertisements on the way are taken in), or None."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                return None
            if isinstance(frame, str):
                self._on_text(frame)
                continue
            if frame[0] != OP_MESSAGE_DATA:
                continue
            recv_ns = time.time_ns()
            _op, sid, log_time = _HEAD.unpack_from(frame)
            cid = self._subs.get(sid)
            if cid is None or cid not in self.channels:
                continue
            data = bytes(frame[_HEAD.size:])
            ch = self.channels[cid]
            return Received(ch["topic"], ch["schemaName"], log_time, recv_ns, data, self._decoder(cid)(data))
        return None

    def collect(self, until: Callable[[list[Received]], bool], timeout: float,
                wanted: Callable[[dict[str, Any]], bool] = lambda ch: True) -> list[Received]:
        """Subscribe to every advertised channel `wanted` accepts (as they appear) and gather message data until
        `until(received)` holds; AssertionError after `timeout` s."""
        got: list[Received] = []
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.subscribe([cid for cid, ch in self.channels.items() if wanted(ch)])
            msg = self.poll(0.2)
            if msg is not None:
                got.append(msg)
                if until(got):
                    return got
            elif until(got):
                return got
        topics = sorted({ch["topic"] for ch in self.channels.values()})
        raise AssertionError(f"not received within {timeout} s: {len(got)} messages; advertised {topics[:40]}")

"""The view's front door (services/view/front.py) in-process, on loopback, before foxglove-sdk's real server: a
refused subprotocol gets the SDK's own refusal; stop() ends open relays at once; connections past MAX_CONNECTIONS
are closed, not queued; and a tile source that failed is asked again after retry_after_s (runtime.geo.tiles)."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from pathlib import Path

import foxglove
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from rssiloc.services.runtime.geo import tiles as tiles_mod
from rssiloc.services.runtime.geo.tiles import FAIL_LIMIT, UrlTiles
from rssiloc.services.view import front
from rssiloc.services.view.front import FrontDoor
from tests.support.foxglove_ws import FoxgloveClient

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]


@pytest.fixture
def door() -> Iterator[FrontDoor]:
    server = foxglove.start_server(name="test", host="127.0.0.1", port=0, context=foxglove.Context())
    fd = FrontDoor("127.0.0.1", 0, server.port, lambda: b"{}")
    fd.start()
    try:
        yield fd
    finally:
        fd.stop()
        server.stop()


def test_an_offer_the_sdk_refuses_gets_its_refusal(door: FrontDoor) -> None:
    with pytest.raises(InvalidStatus) as err:
        connect(f"ws://127.0.0.1:{door.port}", subprotocols=[Subprotocol("nonsense.v9")], open_timeout=10)
    assert err.value.response.status_code == 400


def test_stop_ends_an_open_relay(door: FrontDoor) -> None:
    client = FoxgloveClient(f"ws://127.0.0.1:{door.port}", subprotocols=["foxglove.websocket.v1"])
    try:
        assert client.subprotocol == "foxglove.websocket.v1" and client.server_info["op"] == "serverInfo"
        t0 = time.monotonic()
        door.stop()
        with pytest.raises(ConnectionClosed):
            client.ws.recv(timeout=5)
        assert time.monotonic() - t0 < 1.0  # issue 26 item 2: a service stops within 1 s
    finally:
        client.close()


def test_connections_past_the_limit_are_closed(door: FrontDoor, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(front, "MAX_CONNECTIONS", 2)
    held = [socket.create_connection(("127.0.0.1", door.port), timeout=10) for _ in range(2)]
    try:
        for s in held:  # each is being served (a thread waits for its request head)
            s.sendall(b"GET /state.json HTTP/1.1\r\nHost: x\r\n\r\n")
            assert s.recv(4096).startswith(b"HTTP/1.1 200")
        with socket.create_connection(("127.0.0.1", door.port), timeout=10) as third:
            third.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n")
            assert third.recv(4096) == b""  # closed without an answer
    finally:
        for s in held:
            s.close()


def test_a_failing_tile_server_is_asked_again_later(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    clock = [1000.0]
    monkeypatch.setattr(tiles_mod.time, "monotonic", lambda: clock[0])
    with socket.socket() as closed:  # a port nobody listens on: every fetch fails at once
        closed.bind(("127.0.0.1", 0))
        port = closed.getsockname()[1]
    source = UrlTiles(f"http://127.0.0.1:{port}/{{z}}/{{x}}/{{y}}.png", tmp_path, retry_after_s=60.0)
    for _ in range(FAIL_LIMIT + 2):
        assert source.raw(3, 1, 1) is None
    assert source.counters == {"failed": FAIL_LIMIT, "skipped": 2}
    clock[0] += 61.0
    assert source.raw(3, 1, 1) is None
    assert source.counters["failed"] == FAIL_LIMIT + 1  # asked again
    once = UrlTiles(f"http://127.0.0.1:{port}/{{z}}/{{x}}/{{y}}.png", tmp_path / "b")  # the report's: never again
    for _ in range(FAIL_LIMIT):
        once.raw(3, 1, 1)
    clock[0] += 1e6
    assert once.raw(3, 1, 1) is None and once.counters == {"failed": FAIL_LIMIT, "skipped": 1}

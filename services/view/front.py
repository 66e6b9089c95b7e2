"""`rssiloc view`'s front door on `--host:--port`: the browser map (GET `/`, `/state.json`) and the Foxglove WebSocket
protocol under both of its subprotocol names, relayed to foxglove-sdk's own server on a loopback port.

Entry: `FrontDoor` (`start`, `stop`, `port`). Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import contextlib
import logging
import selectors
import socket
import sys
import threading
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from socketserver import TCPServer
from typing import Any
from urllib.parse import urlsplit

from rssiloc.services.runtime.geo.tiles import TileSource

LEGACY = "foxglove.websocket.v1"  # ws-protocol's name: Lichtblick, @foxglove/ws-protocol, older Studio
CURRENT = "foxglove.sdk.v1"  # foxglove-sdk 0.30's
SDK_PREFIX = "foxglove.sdk."
MAX_CONNECTIONS = 64  # browsers and Foxglove clients at once; a thread each (two page polls per browser at most)
HEAD_TIMEOUT_S = 10.0  # a request head or the SDK's answer slower than this is dropped (a stalled peer)
MAX_HEAD_BYTES = 64 * 1024  # an upgrade answer is ~200 bytes
CHUNK_BYTES = 256 * 1024
PAGE = "map_page.html"
MAX_ZOOM = 22  # slippy-map zooms a tile source may have
TILE_MAX_AGE_S = 24 * 3600  # the browser keeps a tile this long (the view's disk cache keeps them 7 days)
log = logging.getLogger("rssiloc.view.http")


def offered(values: list[str]) -> list[str]:
    """The subprotocol names of Sec-WebSocket-Protocol header values (comma-separated, in order)."""
    return [p.strip() for v in values for p in v.split(",") if p.strip()]


def negotiate(names: list[str]) -> tuple[list[str], str | None]:
    """What to offer the SDK for a client's offer, and the name to answer the client with in place of the SDK's
    (None: the SDK's answer as it is)."""
    if any(n.startswith(SDK_PREFIX) for n in names) or LEGACY not in names:
        return names, None
    return [CURRENT], LEGACY


def upgrade_head(request_line: str, headers: list[tuple[str, str]], names: list[str]) -> bytes:
    """The request head to send the SDK: the client's, with Sec-WebSocket-Protocol set to `names`."""
    lines = [request_line] + [f"{k}: {v}" for k, v in headers if k.lower() != "sec-websocket-protocol"]
    if names:
        lines.append("Sec-WebSocket-Protocol: " + ", ".join(names))
    return ("\r\n".join(lines) + "\r\n\r\n").encode("latin-1")


def answer_head(head: bytes, alias: str | None) -> bytes:
    """The SDK's response head with its Sec-WebSocket-Protocol renamed `alias` (unchanged when None)."""
    if alias is None:
        return head
    lines = head.split(b"\r\n")
    for i, line in enumerate(lines):
        if line.lower().startswith(b"sec-websocket-protocol:"):
            lines[i] = b"Sec-WebSocket-Protocol: " + alias.encode("latin-1")
    return b"\r\n".join(lines)


def tile_address(path: str) -> tuple[int, int, int] | None:
    """(z, x, y) of `/tiles/{z}/{x}/{y}[.ext]`, None when it is not a tile of the world at zoom 0..MAX_ZOOM."""
    parts = path.split("/")
    if len(parts) != 5 or parts[1] != "tiles":
        return None
    z, x, y = parts[2], parts[3], parts[4].split(".", 1)[0]
    if not (z.isdigit() and x.isdigit() and y.isdigit()) or int(z) > MAX_ZOOM:
        return None
    n = 2 ** int(z)
    return (int(z), int(x), int(y)) if int(x) < n and int(y) < n else None


def image_type(data: bytes) -> str | None:
    """The Content-Type of PNG, JPEG or WebP bytes; None for anything else (never served)."""
    if data.startswith(b"\x89PNG\r\n\x1a\n"):
        return "image/png"
    if data.startswith(b"\xff\xd8\xff"):
        return "image/jpeg"
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "image/webp"
    return None


def bind_family(host: str, port: int) -> socket.AddressFamily:
    """The address family to bind `host` with: an IP literal's own; for a name, IPv4 when it has an IPv4 address
    (`localhost` may list ::1 first, and a 127.0.0.1 client must still connect)."""
    families = [info[0] for info in socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)]
    return socket.AF_INET if socket.AF_INET in families else families[0]


def splice(a: socket.socket, b: socket.socket) -> None:
    """Copy bytes both ways until either side closes or fails."""
    with selectors.DefaultSelector() as sel:
        sel.register(a, selectors.EVENT_READ, b)
        sel.register(b, selectors.EVENT_READ, a)
        try:
            while True:
                for key, _ in sel.select():
                    src: socket.socket = key.fileobj  # type: ignore[assignment]
                    data = src.recv(CHUNK_BYTES)
                    if not data:
                        return
                    key.data.sendall(data)
        except OSError:
            return


class _Handler(BaseHTTPRequestHandler):
    server: FrontDoor
    protocol_version = "HTTP/1.1"  # keep-alive: a page polling once a second holds one connection
    rbufsize = 0  # unbuffered: after an upgrade's head, nothing the client sent may sit in a buffer
    timeout = HEAD_TIMEOUT_S

    def log_message(self, format: str, *args: Any) -> None:
        log.debug("%s %s", self.address_string(), format % args)

    def do_GET(self) -> None:
        if self.headers.get("Upgrade", "").lower() == "websocket":
            self._relay()
            return
        path = urlsplit(self.path).path
        if path in ("/", "/index.html"):
            self._send(200, "text/html; charset=utf-8", self.server.page)
        elif path == "/state.json":
            self._send(200, "application/json", self.server.state())
        elif path.startswith("/tiles/") and self.server.tiles is not None:
            self._tile(path)
        else:
            self._send(404, "text/plain; charset=utf-8", b"not found: the map is at /, its data at /state.json\n")

    def _tile(self, path: str) -> None:
        zxy = tile_address(path)
        data = self.server.tile(*zxy) if zxy is not None else None
        kind = image_type(data) if data is not None else None
        if data is None or kind is None:
            self._send(404, "text/plain; charset=utf-8", b"no such tile\n")
        else:
            self._send(200, kind, data, cache=f"max-age={TILE_MAX_AGE_S}")

    def _send(self, code: int, kind: str, body: bytes, cache: str = "no-store") -> None:
        self.send_response(code)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", cache)
        self.send_header("X-Content-Type-Options", "nosniff")
        # nothing leaves the page: tiles come through this server too (--tiles)
        self.send_header("Content-Security-Policy", "default-src 'self'; script-src 'unsafe-inline'; "
                         "style-src 'unsafe-inline'; img-src 'self'; connect-src 'self'")
        self.end_headers()
        self.wfile.write(body)

    def _relay(self) -> None:
        self.close_connection = True
        names, alias = negotiate(offered(self.headers.get_all("Sec-WebSocket-Protocol") or []))
        head = upgrade_head(self.requestline, list(self.headers.items()), names)
        try:
            backend = socket.create_connection(("127.0.0.1", self.server.backend_port), timeout=HEAD_TIMEOUT_S)
        except OSError as exc:
            log.warning("the Foxglove server on 127.0.0.1:%d refused a relay: %s", self.server.backend_port, exc)
            self._send(502, "text/plain; charset=utf-8", b"the Foxglove server is not answering\n")
            return
        with backend:
            try:
                backend.sendall(head)
                got = b""
                while b"\r\n\r\n" not in got and len(got) < MAX_HEAD_BYTES:
                    chunk = backend.recv(CHUNK_BYTES)
                    if not chunk:
                        break
                    got += chunk
                answer, sep, rest = got.partition(b"\r\n\r\n")
                self.connection.sendall(answer_head(answer, alias) + sep + rest)
            except OSError as exc:
                log.info("relay to the Foxglove server failed during the handshake: %s", exc)
                return
            if answer.startswith(b"HTTP/1.1 101"):
                backend.settimeout(None)
                self.connection.settimeout(None)
                log.info("Foxglove client %s connected (%s)", self.address_string(), alias or ", ".join(names))
            splice(self.connection, backend)  # else the rest of the SDK's refusal (its 400), within the timeout


class FrontDoor(ThreadingHTTPServer):
    """The front door (module docstring) on (host, port); `state()` gives /state.json's bytes."""

    daemon_threads = True  # a relay lives as long as its client: stop() closes them

    def __init__(self, host: str, port: int, backend_port: int, state: Callable[[], bytes],
                 tiles: TileSource | None = None) -> None:
        self.address_family = bind_family(host, port)
        self.backend_port = backend_port
        self.state = state
        self.tiles = tiles
        self._tiles_lock = threading.Lock()  # a TileSource is not thread-safe (its counters, MBTiles' connection)
        self.page = resources.files(__package__).joinpath(PAGE).read_bytes()
        self._live: set[Any] = set()
        self._lock = threading.Lock()
        super().__init__((host, port), _Handler)

    def server_bind(self) -> None:
        TCPServer.server_bind(self)  # not HTTPServer's: its getfqdn() is a reverse DNS lookup
        self.server_name, self.server_port = str(self.server_address[0]), int(self.server_address[1])

    def tile(self, z: int, x: int, y: int) -> bytes | None:
        """A tile's bytes from --tiles (cached or fetched, or from the .mbtiles file), or None."""
        if self.tiles is None or not self.tiles.min_zoom <= z <= self.tiles.max_zoom:
            return None
        with self._tiles_lock:
            return self.tiles.raw(z, x, y)

    @property
    def port(self) -> int:
        return int(self.server_address[1])

    def verify_request(self, request: Any, client_address: Any) -> bool:
        with self._lock:
            if len(self._live) >= MAX_CONNECTIONS:
                log.warning("%d connections already: refused %s", MAX_CONNECTIONS, client_address)
                return False
            self._live.add(request)
            return True

    def handle_error(self, request: Any, client_address: Any) -> None:
        """A peer that went away is routine (debug); anything else is logged with its traceback, not printed."""
        exc = sys.exc_info()[1]
        if isinstance(exc, ConnectionError | TimeoutError):
            log.debug("connection from %s ended: %s", client_address, exc)
        else:
            log.warning("request from %s failed", client_address, exc_info=True)

    def shutdown_request(self, request: Any) -> None:
        with self._lock:
            self._live.discard(request)
        super().shutdown_request(request)

    def start(self) -> threading.Thread:
        thread = threading.Thread(target=self.serve_forever, kwargs={"poll_interval": 0.1}, name="view-http",
                                  daemon=True)
        thread.start()
        return thread

    def stop(self) -> None:
        """Stop serving and end every connection (relays included)."""
        self.shutdown()
        with self._lock:
            live = list(self._live)
        for request in live:
            with contextlib.suppress(OSError):
                request.shutdown(socket.SHUT_RDWR)
        self.server_close()

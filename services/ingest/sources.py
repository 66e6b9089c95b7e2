"""MAVLink inputs: UDP (datagrams), TCP and serial (byte streams), .tlog files (records).

Entry: `open_source(conn)`; each source's `read(timeout_s)`, `write(data, address)`, `close()`.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import logging
import os
import re
import select
import socket
import struct
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

log = logging.getLogger("rssiloc.ingest.sources")

UDP_MAX = 65535
UDP_RCVBUF = 8 << 20  # bursts from a fast sender must queue in the kernel, not be dropped (capped by rmem_max)
STREAM_READ = 65536
RECONNECT_S = 1.0  # a serial device or TCP peer that went away is retried this often
WRITE_TIMEOUT_S = 1.0  # longest a command frame waits for a stream to take it
GCS_HEARTBEAT_S = 1.0  # udpout: the remote end learns our address from the datagrams we send
TLOG_STAMP = struct.Struct(">Q")  # .tlog record: 8-byte big-endian UNIX us, then one MAVLink frame
SERIAL_RE = re.compile(r"^(?P<dev>[^,]+)(?:,(?P<baud>\d+))?$")


def _host_port(spec: str) -> tuple[str, int]:
    host, _, port = spec.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"expected HOST:PORT, got {spec!r}")
    return host, int(port)


def _wait_readable(fd: Any, timeout_s: float) -> bool:
    ready, _, _ = select.select([fd], [], [], max(0.0, timeout_s))
    return bool(ready)


class UdpSource:
    """udpin:HOST:PORT (listen) or udpout:HOST:PORT (send a GCS heartbeat to the remote, hear its replies)."""

    units = True
    finite = False
    generation = 0

    def __init__(self, spec: str, listen: bool, heartbeat: Callable[[], bytes] | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF)
        host, port = _host_port(spec)
        self._remote: tuple[str, int] | None = None
        if listen:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind((host, port))
        else:
            self._remote = (host, port)
            self.sock.bind(("0.0.0.0", 0))
        self.sock.setblocking(False)
        self.senders: list[Any] = []  # the sender address of each datagram of the last read
        self._heartbeat = heartbeat
        self._next_heartbeat = 0.0
        self.local_address = self.sock.getsockname()

    def _send_heartbeat(self) -> None:
        if self._remote is None or self._heartbeat is None:
            return
        now = time.monotonic()
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + GCS_HEARTBEAT_S
            try:
                self.sock.sendto(self._heartbeat(), self._remote)
            except OSError as exc:  # the remote is not up yet: keep trying, it is UDP
                log.debug("heartbeat to %s failed: %s", self._remote, exc)

    def read(self, timeout_s: float) -> list[bytes] | None:
        self._send_heartbeat()
        self.senders = []
        if not _wait_readable(self.sock, timeout_s):
            return []
        out: list[bytes] = []
        while len(out) < 256:  # drain a burst, but come back to the loop for status and stop checks
            try:
                data, addr = self.sock.recvfrom(UDP_MAX)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # e.g. ICMP port unreachable reported on udpout: the peer is not up yet
                log.debug("udp receive: %s", exc)
                break
            out.append(data)
            self.senders.append(addr)
        return out

    def write(self, data: bytes, address: Any = None) -> None:
        target = address or self._remote
        if target is None:
            raise OSError("no address to send to: nothing heard from the autopilot yet")
        self.sock.sendto(data, target)

    def close(self) -> None:
        self.sock.close()


class _ReconnectingStream:
    """A byte stream that reopens itself after any error; subclasses implement _open() and _recv()."""

    units = False
    finite = False

    def __init__(self, describe: str, on_error: Callable[[str], None]) -> None:
        self.describe = describe
        self._on_error = on_error
        self.generation = 0
        self._handle: Any = None
        self._retry_at = 0.0

    def _open(self) -> Any:
        raise NotImplementedError

    def _recv(self, handle: Any) -> bytes:
        raise NotImplementedError

    def _close_handle(self, handle: Any) -> None:
        handle.close()

    def _fail(self, what: str, exc: BaseException | str) -> None:
        self._on_error(f"{self.describe}: {what}: {exc}")
        if self._handle is not None:
            try:
                self._close_handle(self._handle)
            except OSError:
                log.debug("close failed", exc_info=True)
        self._handle = None
        self._retry_at = time.monotonic() + RECONNECT_S

    def ensure_open(self) -> bool:
        if self._handle is not None:
            return True
        if time.monotonic() < self._retry_at:
            return False
        try:
            self._handle = self._open()
        except (OSError, ValueError) as exc:
            self._fail("open failed", exc)
            return False
        self.generation += 1
        log.info("%s open", self.describe)
        return True

    def _fd(self, handle: Any) -> Any:
        return handle

    def read(self, timeout_s: float) -> list[bytes] | None:
        if not self.ensure_open():
            time.sleep(min(timeout_s, max(0.0, self._retry_at - time.monotonic())))  # waiting to retry a link
            return []
        handle = self._handle
        try:
            if not _wait_readable(self._fd(handle), timeout_s):
                return []
            data = self._recv(handle)
        except (OSError, ValueError) as exc:  # pyserial raises SerialException (an OSError) when the device goes
            self._fail("read failed", exc)
            return []
        if not data:
            self._fail("closed", "end of stream")
            return []
        return [data]

    def write(self, data: bytes, address: Any = None) -> None:
        handle = self._handle  # read once: the reader thread may reopen the link meanwhile
        if handle is None:
            raise OSError(f"{self.describe} is not open")
        self._send(handle, bytes(data))

    def _send(self, handle: Any, data: bytes) -> None:
        """A socket: whole `data` within WRITE_TIMEOUT_S, without ever blocking in send itself."""
        deadline = time.monotonic() + WRITE_TIMEOUT_S
        view = memoryview(data)
        while view:
            left = deadline - time.monotonic()
            _, writable, _ = select.select([], [handle], [], max(0.0, left))
            if not writable:
                raise TimeoutError(f"{self.describe}: the peer took no bytes for {WRITE_TIMEOUT_S:g} s")
            try:
                view = view[handle.send(view, socket.MSG_DONTWAIT):]
            except (BlockingIOError, InterruptedError):
                continue

    def close(self) -> None:
        if self._handle is not None:
            self._close_handle(self._handle)
            self._handle = None


class TcpClientSource(_ReconnectingStream):
    """tcp:HOST:PORT: connect, reconnect after a drop."""

    def __init__(self, spec: str, on_error: Callable[[str], None]) -> None:
        super().__init__(f"tcp:{spec}", on_error)
        self._addr = _host_port(spec)

    def _open(self) -> Any:
        return socket.create_connection(self._addr, timeout=2.0)

    def _recv(self, handle: Any) -> bytes:
        return bytes(handle.recv(STREAM_READ))


class TcpServerSource(_ReconnectingStream):
    """tcpin:HOST:PORT: listen, serve one client at a time; the next client may connect after one leaves."""

    def __init__(self, spec: str, on_error: Callable[[str], None]) -> None:
        super().__init__(f"tcpin:{spec}", on_error)
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listener.bind(_host_port(spec))
        self._listener.listen(1)
        self.local_address = self._listener.getsockname()

    def ensure_open(self) -> bool:
        return self._handle is not None

    def read(self, timeout_s: float) -> list[bytes] | None:
        if self._handle is None:
            if not _wait_readable(self._listener, timeout_s):
                return []
            conn, addr = self._listener.accept()
            self._handle = conn
            self.generation += 1
            log.info("%s: client %s connected", self.describe, addr)
            return []
        return super().read(timeout_s)

    def _recv(self, handle: Any) -> bytes:
        return bytes(handle.recv(STREAM_READ))

    def _fail(self, what: str, exc: BaseException | str) -> None:
        super()._fail(what, exc)
        self._retry_at = 0.0  # a server does not wait to retry: the next client may connect at once

    def close(self) -> None:
        super().close()
        self._listener.close()


class SerialSource(_ReconnectingStream):
    """DEVICE[,BAUD] (default 57600, the SiK telemetry radio): reopened when the device disappears and returns."""

    DEFAULT_BAUD = 57600

    def __init__(self, spec: str, on_error: Callable[[str], None]) -> None:
        m = SERIAL_RE.match(spec)
        if m is None:
            raise ValueError(f"expected DEVICE[,BAUD], got {spec!r}")
        self._device = m["dev"]
        self._baud = int(m["baud"] or self.DEFAULT_BAUD)
        super().__init__(f"serial:{self._device}@{self._baud}", on_error)

    def _open(self) -> Any:
        import serial  # pyserial: only needed for serial links

        # write_timeout: a command frame gives up rather than hold the writer (set at open: setting it later
        # reconfigures the port under the reader)
        return serial.Serial(self._device, self._baud, timeout=0, write_timeout=WRITE_TIMEOUT_S)

    def _fd(self, handle: Any) -> Any:
        return handle.fileno()

    def _recv(self, handle: Any) -> bytes:
        return bytes(handle.read(max(1, handle.in_waiting)))

    def _send(self, handle: Any, data: bytes) -> None:
        handle.write(data)  # pyserial raises SerialTimeoutException (an OSError) after WRITE_TIMEOUT_S


class TlogSource:
    """A .tlog file: each record (8-byte big-endian UNIX us + one frame) is a unit.

    `rate="realtime"` paces records by their recorded timestamps; `asfast` reads as fast as the consumer takes them.
    A record that does not start with a MAVLink start byte (a damaged file) is skipped up to the next start byte and
    counted through `on_garbage`.
    """

    units = True
    finite = True
    generation = 0
    BATCH = 512

    def __init__(self, path: str, rate: str, on_garbage: Callable[[str], None]) -> None:
        self._data = Path(path).read_bytes()
        self._pos = 0
        self._record_start = 0
        self._realtime = rate == "realtime"
        self._on_garbage = on_garbage
        self._t0_file: int | None = None
        self._t0_wall = 0.0

    def _next_record(self) -> tuple[int, bytes] | None:
        data, n = self._data, len(self._data)
        while self._pos + TLOG_STAMP.size < n:
            p = self._pos + TLOG_STAMP.size
            stx = data[p]
            if stx in (0xFE, 0xFD):
                plen = data[p + 1] if p + 1 < n else 0
                if stx == 0xFE:
                    total = 6 + plen + 2
                else:
                    signed = p + 2 < n and data[p + 2] & 0x01
                    total = 10 + plen + 2 + (13 if signed else 0)
                (stamp,) = TLOG_STAMP.unpack_from(data, self._pos)
                self._record_start = self._pos
                self._pos = p + total
                return stamp, data[p:min(p + total, n)]
            nxt = min((i for i in (data.find(b"\xfd", p), data.find(b"\xfe", p)) if i >= 0), default=n)
            self._on_garbage(f"{nxt - p} bytes at offset {p} are not a tlog record")
            self._pos = max(nxt - TLOG_STAMP.size, self._pos + 1)
        return None

    def records(self) -> Iterator[tuple[int, bytes]]:
        """Every remaining record as (UNIX us, frame bytes), in file order, at once: damaged parts skipped and
        counted (offline readers that need each record's time)."""
        while (rec := self._next_record()) is not None:
            yield rec

    def read(self, timeout_s: float) -> list[bytes] | None:
        out: list[bytes] = []
        while len(out) < self.BATCH:
            rec = self._next_record()
            if rec is None:
                return out if out else None
            stamp, frame = rec
            if self._realtime:
                if self._t0_file is None:
                    self._t0_file, self._t0_wall = stamp, time.monotonic()
                delay = self._t0_wall + (stamp - self._t0_file) * 1e-6 - time.monotonic()
                if delay > 0:
                    self._pos = self._record_start  # not due yet: read it again next time
                    if not out:
                        time.sleep(min(delay, timeout_s))  # pacing a replay to its recorded timing
                    return out
            out.append(frame)
        return out

    def close(self) -> None:
        self._data = b""


SCHEMES = ("udpin", "udp", "udpout", "tcp", "tcpin")
SCHEME_RE = re.compile(r"^(?P<scheme>[A-Za-z][A-Za-z0-9+.-]*):(?P<rest>.*)$")


def check_conn(conn: str) -> None:
    """Raise ValueError (one line) for a connection string `open_source` cannot take, without opening anything:
    an unknown scheme, a HOST:PORT without a host or with a port outside 1..65535, a .tlog file that is not there,
    a serial DEVICE[,BAUD] with a bad baud rate. A serial device that is absent is fine: it is retried until it
    appears (a USB radio plugged in late)."""
    if not conn:
        raise ValueError("--mavlink is empty")
    m = SCHEME_RE.match(conn)
    if m is not None and m["scheme"] in SCHEMES:
        _host, port = _host_port(m["rest"])
        if not 1 <= port <= 65535:
            raise ValueError(f"--mavlink {conn!r}: port {port} is not in 1..65535")
        return
    if conn.lower().endswith(".tlog"):
        if not os.path.isfile(conn):
            raise ValueError(f"--mavlink {conn!r}: no such tlog file")
        if not os.access(conn, os.R_OK):
            raise ValueError(f"--mavlink {conn!r}: tlog file not readable")
        return
    if m is not None and len(m["scheme"]) > 1:  # a one-letter "scheme" is a Windows path (C:/...)
        raise ValueError(f"--mavlink {conn!r}: unknown scheme {m['scheme']!r} (expected one of "
                         f"{', '.join(s + ':' for s in SCHEMES)}, a DEVICE[,BAUD] or a FILE.tlog)")
    sm = SERIAL_RE.match(conn)
    if sm is None or (sm["baud"] is not None and int(sm["baud"]) <= 0):
        raise ValueError(f"--mavlink {conn!r}: expected DEVICE[,BAUD] with a positive baud rate")


def open_source(conn: str, rate: str = "asfast", on_error: Callable[[str], None] | None = None,
                heartbeat: Callable[[], bytes] | None = None) -> Any:
    """The source for a pymavlink-style connection string: udpin:, udp:, udpout:, tcp:, tcpin:, a .tlog file path,
    or a serial DEVICE[,BAUD]. `on_error(detail)` is told about link errors and damaged file bytes."""
    report = on_error or (lambda detail: log.warning("%s", detail))
    if conn.startswith("udpin:"):
        return UdpSource(conn[6:], listen=True)
    if conn.startswith("udp:"):
        return UdpSource(conn[4:], listen=True)
    if conn.startswith("udpout:"):
        return UdpSource(conn[7:], listen=False, heartbeat=heartbeat)
    if conn.startswith("tcp:"):
        return TcpClientSource(conn[4:], report)
    if conn.startswith("tcpin:"):
        return TcpServerSource(conn[6:], report)
    if conn.lower().endswith(".tlog"):
        if not os.path.isfile(conn):
            raise ValueError(f"no such tlog file: {conn}")
        return TlogSource(conn, rate, report)
    return SerialSource(conn, report)

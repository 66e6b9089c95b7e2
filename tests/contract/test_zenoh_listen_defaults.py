"""What the processes really bind with no network flags: `rssiloc router` listens on
tcp/127.0.0.1:7447 and a peer on a loopback port, and neither opens a UDP (multicast scouting) socket. The sockets
are read from /proc (the process's file descriptors matched against the kernel's tcp/udp tables), not from config.
A control with --multicast-scouting shows the check sees the scouting socket when there is one."""

from __future__ import annotations

import os
import re
import socket
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.harness import Proc, free_port, spawn, wait_until

TCP_LISTEN = "0A"
SCOUTING_PORT = 7446  # zenoh's multicast scouting port (224.0.0.224:7446)


@dataclass(frozen=True)
class Sock:
    proto: str  # tcp, tcp6, udp, udp6
    addr: str  # "127.0.0.1", "0.0.0.0", "::", ...
    port: int
    state: str


def _addr(hex_addr: str) -> str:
    raw = bytes.fromhex(hex_addr)
    if len(raw) == 4:
        return socket.inet_ntop(socket.AF_INET, raw[::-1])
    # /proc prints IPv6 as four host-order 32-bit words
    words = b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4))
    return socket.inet_ntop(socket.AF_INET6, words)


def sockets_of(pid: int) -> list[Sock]:
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            m = re.fullmatch(r"socket:\[(\d+)\]", os.readlink(fd))
        except OSError:
            continue
        if m:
            inodes.add(m.group(1))
    found = []
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        table = Path(f"/proc/{pid}/net/{proto}")
        for line in table.read_text().splitlines()[1:]:
            cols = line.split()
            if cols[9] in inodes:
                hex_addr, hex_port = cols[1].split(":")
                found.append(Sock(proto, _addr(hex_addr), int(hex_port, 16), cols[3]))
    return found


def start(tmp_path: Path, name: str, *flags: str) -> Proc:
    proc = spawn(name, ["rssiloc.services.runtime.bus.router", "--instance", name, "--log-level", "INFO", *flags],
                 tmp_path)
    wait_until(lambda: "ready (rssiloc/alive/" in proc.log(), 20, lambda: f"{name} never ready:\n{proc.log()}",
               [proc])
    return proc


def listeners(socks: list[Sock]) -> list[Sock]:
    return [s for s in socks if s.proto.startswith("tcp") and s.state == TCP_LISTEN]


@pytest.mark.timeout(60)
def test_router_without_flags_listens_on_loopback_7447_only(tmp_path: Path) -> None:
    with socket.socket() as probe:  # the port the default takes must be ours to take, or the test proves nothing
        assert probe.connect_ex(("127.0.0.1", 7447)) != 0, "something already listens on 127.0.0.1:7447"
    proc = start(tmp_path, "router-default")
    try:
        socks = sockets_of(proc.popen.pid)
        assert [(s.addr, s.port) for s in listeners(socks)] == [("127.0.0.1", 7447)], socks
        assert not [s for s in socks if s.proto.startswith("udp")], f"a UDP (scouting) socket is open: {socks}"
    finally:
        assert proc.stop() == 0


@pytest.mark.timeout(60)
def test_peer_without_flags_listens_on_a_loopback_port_only(tmp_path: Path) -> None:
    proc = start(tmp_path, "peer-default", "--mode", "peer")
    try:
        socks = sockets_of(proc.popen.pid)
        tcp = listeners(socks)
        assert len(tcp) == 1 and tcp[0].addr == "127.0.0.1" and tcp[0].port != 0, socks
        assert not [s for s in socks if s.proto.startswith("udp")], f"a UDP (scouting) socket is open: {socks}"
    finally:
        assert proc.stop() == 0


@pytest.mark.timeout(60)
def test_control_multicast_scouting_flag_opens_the_scouting_socket(tmp_path: Path) -> None:
    port = free_port()
    proc = start(tmp_path, "router-scouting", "--listen", f"tcp/127.0.0.1:{port}", "--multicast-scouting")
    try:
        socks = sockets_of(proc.popen.pid)
        assert [(s.addr, s.port) for s in listeners(socks)] == [("127.0.0.1", port)], socks
        assert any(s.proto.startswith("udp") and s.port == SCOUTING_PORT for s in socks), socks
    finally:
        assert proc.stop() == 0

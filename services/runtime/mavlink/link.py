"""Open any pymavlink connection string with the rssiloc dialect.

mavutil keeps the dialect in a module global, `mavutil.mavlink`, chosen by `set_dialect` among the dialects shipped
inside pymavlink. Ours is generated outside site-packages, so we install it there before opening a link; every link
in an rssiloc process uses the same dialect, so the global is set once and never changes.
"""

from __future__ import annotations

import socket
from typing import Any

from pymavlink import mavutil

from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect


def dialect() -> Any:
    module = mavlink_dialect.load()
    if mavutil.mavlink is not module:
        mavutil.mavlink = module
        mavutil.current_dialect = "rssiloc"
    return module


def open_link(conn: str, source_system: int = 255, source_component: int = 0, **kwargs: Any) -> Any:
    """mavutil.mavlink_connection(conn) speaking MAVLink 2 with the rssiloc dialect (RSSI_SCAN included)."""
    dialect()
    link = mavutil.mavlink_connection(conn, source_system=source_system, source_component=source_component, **kwargs)
    if isinstance(link, mavutil.mavudp) and not link.udp_server and not link.broadcast:
        bind_outgoing(link.port, link.destination_addr)
    return link


def bind_outgoing(sock: socket.socket, destination: tuple[str, int]) -> None:
    """Bind an outgoing UDP socket to the one local address that routes to `destination` (loopback for a loopback
    peer) instead of leaving the OS to bind every interface (0.0.0.0) at the first send, where anyone on any
    network could answer it. A destination that cannot be resolved or routed is left to the first send's error."""
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.connect(destination)  # no packet: the kernel only picks the route and its source address
            local = probe.getsockname()[0]
        sock.bind((local, 0))
    except OSError:
        return

"""An outgoing UDP link (the simulator's udpout) is bound to the address that routes to its peer, not to every
interface (issue 24 item 7: it was 0.0.0.0, so anyone on any network could send it commands)."""

from __future__ import annotations

import socket

from rssiloc.services.runtime.bus.processes import free_port
from rssiloc.services.runtime.mavlink.link import bind_outgoing, open_link


def test_udpout_to_loopback_listens_on_loopback_only() -> None:
    link = open_link(f"udpout:127.0.0.1:{free_port(socket.SOCK_DGRAM)}")
    try:
        assert link.port.getsockname()[0] == "127.0.0.1"
    finally:
        link.close()


def test_an_unroutable_destination_is_left_to_the_first_send() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        bind_outgoing(s, ("256.0.0.1", 14550))  # not an address: no bind, no error here
        assert s.getsockname() == ("0.0.0.0", 0)

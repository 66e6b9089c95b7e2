"""The estimate on the pilot's ground station (issue 26 item 6): a real ingest on a UDP link, an estimate published
on the bus, and a stock pymavlink peer (the `common` dialect, what QGroundControl and Mission Planner speak) on the
link's other end receives its STATUSTEXT and ADSB_VEHICLE marker; the time from publication to arrival is printed."""

from __future__ import annotations

import socket
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as stock

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Estimate
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from tests.harness import LocalBus, free_port, wait_until

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]


def test_a_stock_gcs_peer_sees_the_estimate(bus: LocalBus, tmp_path: Path) -> None:
    port = free_port(socket.SOCK_DGRAM)
    ingest = bus.start("ingest", "rssiloc.services.ingest", "--mavlink", f"udpin:127.0.0.1:{port}",
                       "--gcs-report", "marker", "--vehicle", "v1")
    bus.wait_alive("ingest", proc=ingest)
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(0.2)
    mav = stock.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = bytes(mav.heartbeat_encode(stock.MAV_TYPE_QUADROTOR, stock.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 4).pack(mav))
    me = Bus(bus.session)
    got: dict[str, tuple[Any, float]] = {}  # message type -> (the first one, when it arrived)
    parser = stock.MAVLink(None)
    parser.robust_parsing = True
    published: list[float] = []
    t_ns = 1_750_000_000 * 10**9

    def step() -> bool:
        peer.sendto(hb, ("127.0.0.1", port))  # the autopilot's side of the link: ingest learns where it is
        est = Estimate(t_ns=t_ns + len(published) * 10 * 10**9, vehicle="v1", channel=2, site="gcs", method="ml",
                       lat=35.72806709, lon=-78.69730398, n_samples=120, radius95_m=18.0)
        me.publish(keys.estimate("v1", 2, "gcs"), est)
        published.append(time.monotonic())
        try:
            while True:
                data = peer.recv(4096)
                for m in parser.parse_buffer(data) or []:
                    got.setdefault(m.get_type(), (m, time.monotonic()))
        except TimeoutError:
            pass
        return "STATUSTEXT" in got and "ADSB_VEHICLE" in got

    wait_until(step, 60, lambda: f"no estimate on the link; got {sorted(got)}\n{ingest.log()[-2000:]}",
               watch=[ingest], poll_s=0.0)
    text, t_text = got["STATUSTEXT"]
    adsb, _t = got["ADSB_VEHICLE"]
    assert text.text == "RSSI ch2 35.728067,-78.697304 r95 18m" and text.get_srcSystem() == 255
    assert adsb.callsign == "RSSI2" and (adsb.lat, adsb.lon) == (357280671, -786973040)
    print(f"estimate published -> STATUSTEXT at the peer: {t_text - published[-1] + 0.2:.3f} s at most")
    peer.close()

"""Ingest against a real ArduPilot (issue 25 item 1): ArduCopter SITL streams almost nothing until asked; ingest
asks for what it needs and publishes positions (it published none in 25 s before). Skips without the SITL binary
(tests/support/sitl.py says where it is expected)."""

from __future__ import annotations

from pathlib import Path

import pytest

from rssiloc.schemas.messages import ServiceStatus, VehiclePosition
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from tests.harness import LocalBus, Waiter
from tests.support.sitl import sitl

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]


@pytest.mark.parametrize("requests", [True, False], ids=["asks", "no-stream-requests"])
def test_ingest_asks_arducopter_for_its_streams(requests: bool, bus: LocalBus, tmp_path: Path) -> None:
    with sitl(tmp_path / "sitl") as ap:
        me = Bus(bus.session)
        positions, status = Waiter(), Waiter()
        me.subscribe("rssiloc/*/position", VehiclePosition, positions)
        me.subscribe("rssiloc/*/status/ingest", ServiceStatus, status)
        flags = [] if requests else ["--no-stream-requests"]
        ingest = bus.start("ingest", "rssiloc.services.ingest", "--mavlink", f"tcp:127.0.0.1:{ap.port}",
                           "--status-period-s", "1", *flags)
        bus.wait_alive("ingest", proc=ingest)
        if requests:
            # the EKF and GPS take ~9 s of wall time at speedup 5; then fixes at the rate asked for
            assert positions.wait(lambda: len(positions.items) >= 20, 120), \
                f"{ingest.log()[-3000:]}\n{ap.log()[-2000:]}"
            lat = positions.items[-1][1].lat
            assert abs(lat - 35.7275) < 0.01  # SITL's home, not null island
            asked = lambda: any(m.counters.get("link_stream_requests", 0) >= 3 for _k, m in status.items)  # noqa: E731
            assert status.wait(asked, 30)
        else:
            # never asked: the status says what is missing, and nothing is published
            assert status.wait(lambda: any(m.counters.get("stream_missing_GLOBAL_POSITION_INT") == 1
                                           for _k, m in status.items), 60), ingest.log()[-3000:]
            assert positions.items == []
            assert all(m.counters.get("link_stream_requests", 0) == 0 for _k, m in status.items)
        assert ingest.stop() == 0

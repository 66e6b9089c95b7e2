"""Link loss leaves the aircraft to ArduPilot's own failsafe (issue 25 item 4): with FS_GCS_ENABLE = 1 (RTL)
configured, ArduCopter SITL flying in GUIDED with `rssiloc ingest --accept-commands` on its telemetry port, the
ground station goes silent and ingest stops (the link to rssiloc and the pilot lost): ArduPilot, not rssiloc,
switches to RTL within its FS_GCS_TIMEOUT, and says so. Skips without the SITL binary."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import pytest

from rssiloc.services.runtime.geo.fence_upload import FenceLink
from rssiloc.services.simulator.scenarios import build, fence_geojson
from tests.harness import LocalBus, free_port
from tests.support.sitl import sitl
from tests.support.sitl_pilot import COPTER_MODES, Pilot

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]
FS_TIMEOUT_S = 20.0  # FS_GCS_TIMEOUT, s of ArduPilot's time: heartbeats come once a wall second = 5 s of SITL's at 5x


def test_link_loss_leaves_the_aircraft_to_arducopters_failsafe(bus: LocalBus, tmp_path: Path) -> None:
    sc = build("afar", 0)
    fence = tmp_path / "fence.geojson"
    fence.write_text(json.dumps(fence_geojson(sc)))
    port = free_port(socket.SOCK_DGRAM)
    with sitl(tmp_path / "sitl", home=f"{sc.home[0]},{sc.home[1]},{sc.home[2]},0",
              serial1=f"udpclient:127.0.0.1:{port}") as ap:
        pilot = Pilot(ap.port)
        try:
            params = FenceLink(pilot.m, *pilot.target)
            assert params.set_param("FS_GCS_ENABLE", 1) == 1  # configured: RTL on the ground station's loss
            assert params.set_param("FS_GCS_TIMEOUT", FS_TIMEOUT_S) == FS_TIMEOUT_S
            ingest = bus.start("ingest", "rssiloc.services.ingest", "--mavlink", f"udpin:127.0.0.1:{port}",
                               "--accept-commands", "--fence", str(fence), "--alt-min-m", "40", "--alt-max-m", "40",
                               "--insecure-commands")
            bus.wait_alive("ingest", proc=ingest)
            pilot.arm_and_take_off(40.0)
            assert pilot.mode == COPTER_MODES["GUIDED"]
            n_texts = len(pilot.texts)
            pilot.silent = True  # the ground station's heartbeats stop ...
            assert ingest.stop() == 0  # ... and so does rssiloc's link (ingest sends a GCS heartbeat too)
            end = time.monotonic() + 60
            while pilot.mode != COPTER_MODES["RTL"] and time.monotonic() < end:
                pilot.pump(0.1)
            said = list(pilot.texts)[n_texts:]
            assert pilot.mode == COPTER_MODES["RTL"], f"mode {pilot.mode}; ArduPilot said {said}"
            assert any("failsafe" in t.lower() for t in said), said
        finally:
            pilot.close()

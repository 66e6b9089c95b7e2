"""Every service can be stopped while it waits for a router that is not there (issue 26 item 2): it says what it
waits for, and SIGTERM or SIGINT ends it cleanly (exit 0, "stopped before the session opened"). Before, zenoh.open
blocked the main thread in native code, where Python runs no signal handler: only SIGKILL ended it."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import pytest

from rssiloc.services.runtime.bus.processes import free_port
from tests.harness import spawn, wait_until

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]


def service_args(service: str, tmp: Path) -> list[str]:
    """The least each service needs to start (the flags it requires), writing only under `tmp`."""
    fence = tmp / "fence.geojson"
    ring = [[8.53, 47.38], [8.55, 47.38], [8.55, 47.40], [8.53, 47.40], [8.53, 47.38]]
    fence.write_text(json.dumps({"type": "Polygon", "coordinates": [ring]}))
    return {
        "estimator": ["--site", "gcs"],
        "recorder": ["--out", str(tmp / "out.mcap")],
        "ingest": ["--mavlink", f"udpin:127.0.0.1:{free_port()}"],
        "planner": ["--vehicle", "v1", "--fence", str(fence), "--airframe", "multirotor", "--alt-m", "40"],
        "relay": ["--role", "gcs", "--vehicle", "v1", "--store", str(tmp / "store")],
        "simulate": ["--scenario", "demo", "--mavlink", f"udpout:127.0.0.1:{free_port()}"],
        "view": ["--port", str(free_port())],
    }[service]


# each service once, SIGTERM and SIGINT in turn (both reach the same handler: service.install_stop_handlers)
CASES = [("estimator", signal.SIGTERM), ("recorder", signal.SIGINT), ("ingest", signal.SIGTERM),
         ("planner", signal.SIGINT), ("relay", signal.SIGTERM), ("simulate", signal.SIGINT), ("view", signal.SIGTERM)]


@pytest.mark.parametrize(("service", "signum"), CASES, ids=[f"{s}-{signal.Signals(n).name}" for s, n in CASES])
def test_a_service_waiting_for_its_router_stops_on_a_signal(service: str, signum: int, tmp_path: Path) -> None:
    nobody = f"tcp/127.0.0.1:{free_port()}"  # a port nothing listens on
    proc = spawn(service, ["rssiloc", service, *service_args(service, tmp_path), "--mode", "client", "--connect",
                           nobody, "--no-multicast-scouting"], tmp_path / "logs")
    try:
        wait_until(lambda: f"waiting for {nobody}" in proc.log(), 60, lambda: f"no wait line:\n{proc.log()}",
                   watch=[proc])
        proc.signal(signum)
        assert proc.wait(30) == 0, proc.log()
        assert "stopped before the session opened" in proc.log()
    finally:
        proc.stop()
    assert not (tmp_path / "out.mcap").exists()  # nothing was opened for a session that never was

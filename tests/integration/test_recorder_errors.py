"""The recorder refuses an unwritable path at start, and stops loudly (exit 1) when the disk fills while running."""

from __future__ import annotations

from pathlib import Path

import pytest

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from tests.harness import LocalBus

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]


def test_unwritable_path_is_refused_at_start(bus: LocalBus, tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    proc = bus.start("recorder", "rssiloc.services.recorder", "--out", str(blocker / "sub" / "rec.mcap"))
    assert proc.wait(30) == 2
    assert "cannot create" in proc.log()


def test_disk_full_while_recording_stops_loudly(bus: LocalBus) -> None:
    # /dev/full accepts the open and fails every write with ENOSPC: a disk that is full from the first chunk
    proc = bus.start("recorder", "rssiloc.services.recorder", "--out", "/dev/full", "--flush-s", "0.1")
    bus.wait_alive("recorder", proc=proc)
    me = Bus(bus.session)
    for i in range(50):
        me.publish(keys.rssi("v1", 0), RssiSample(10**18 + i, "v1", 0, 40.8, 29.36, 150.0, 100.0, -70.0))
    assert proc.wait(30) == 1
    log = proc.log()
    assert "write error, recording stopped" in log and "No space left on device" in log

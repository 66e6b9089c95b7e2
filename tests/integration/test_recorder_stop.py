"""SIGTERM stops the recorder with a finished file even while the bus never goes quiet."""

from __future__ import annotations

import signal
import threading
from pathlib import Path

import pytest
from mcap.reader import make_reader

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample
from rssiloc.services.recorder.__main__ import STOP_DRAIN_S
from tests.harness import LocalBus, start_recorder

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]


def test_sigterm_on_a_busy_bus_finishes_the_file(bus: LocalBus, tmp_path: Path) -> None:
    out = tmp_path / "busy.mcap"
    recorder, me, status = start_recorder(bus, out)
    done = threading.Event()

    def sender() -> None:  # 100 Hz, so the recorder's 0.1 s poll of its inbox never comes back empty
        i = 0
        while not done.is_set():
            me.publish(keys.rssi("v1", 0), RssiSample(1_714_554_000_000_000_000 + i, "v1", 0, 40.8, 29.36, 150.0,
                                                      100.0, -70.0))
            i += 1
            done.wait(0.01)

    thread = threading.Thread(target=sender, daemon=True)
    thread.start()
    try:
        assert status.wait(lambda: any(m.counters.get("recorded", 0) >= 50 for _k, m in status.items), 20)
        recorder.signal(signal.SIGTERM)
        code = recorder.popen.wait(STOP_DRAIN_S + 10.0)  # it may drain for STOP_DRAIN_S, not forever
    finally:
        done.set()
        thread.join(5)
    assert code == 0, recorder.log()
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()  # the summary section exists: the file was finished, not cut
    assert summary is not None and summary.statistics is not None and summary.statistics.message_count >= 50

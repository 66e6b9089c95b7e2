"""A real recorder process killed with SIGKILL mid-recording: what it received over a second ago survives."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample
from rssiloc.schemas.validation import decode
from rssiloc.services.recorder.recover import recover
from tests.harness import REPO, LocalBus, child_env, start_recorder

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]
RATE_HZ = 400
SECONDS = 3.0


def test_sigkill_loses_at_most_the_last_second(bus: LocalBus, tmp_path: Path) -> None:
    out = tmp_path / "crash.mcap"
    recorder, me, status = start_recorder(bus, out, "--flush-s", "0.5")
    sent_at: list[tuple[float, int]] = []
    t0 = time.monotonic()
    i = 0
    while (now := time.monotonic()) - t0 < SECONDS:
        msg = RssiSample(1_714_554_000_000_000_000 + i, "v1", 0, 40.8, 29.36, 150.0, 100.0, -70.0)
        me.publish(keys.rssi("v1", 0), msg)
        sent_at.append((now, msg.t_ns))
        i += 1
        time.sleep(max(0.0, t0 + i / RATE_HZ - time.monotonic()))  # pacing the sender, not waiting on readiness
    # the recorder has seen (nearly) everything before it dies: the kill is the only cause of loss below
    assert status.wait(lambda: any(m.counters.get("recorded", 0) >= 0.95 * len(sent_at) for _k, m in status.items),
                       20)
    kill_time = time.monotonic()
    recorder.signal(signal.SIGKILL)
    recorder.wait(10)
    assert recorder.popen.returncode == -signal.SIGKILL

    fixed = tmp_path / "fixed.mcap"
    result = recover(out, fixed)
    assert not result.complete and result.messages > 0
    with open(fixed, "rb") as f:
        got = {decode(RssiSample, m.data).t_ns for _s, c, m in make_reader(f).iter_messages() if "/rssi/" in c.topic}
    older = [t for (sent, t) in sent_at if sent < kill_time - 1.0]
    kept = sum(1 for t in older if t in got)
    assert kept >= 0.99 * len(older), (kept, len(older))

    cli = subprocess.run([sys.executable, "-m", "rssiloc", "recover", str(out), "--out", str(tmp_path / "c.mcap")],
                         cwd=REPO, env=child_env(), capture_output=True, text=True, timeout=60)
    assert cli.returncode == 0 and f"recovered {result.messages} messages" in cli.stdout, cli.stderr

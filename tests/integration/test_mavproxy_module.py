"""MAVProxy's `module load rssiloc` (issue 26 item 6): a real MAVProxy, its master a real ingest's UDP link, hears
the estimate published on the bus as ingest sends it back (STATUSTEXT and the ADS-B marker), prints its own console
line, draws a 95% circle and a label on a map module (a printing stand-in for the window: wxPython cannot open one
headless), lists it on `rssiloc list` and removes it on `rssiloc clear`."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import MAVProxy  # noqa: F401  # scripts/ensure_mavproxy.sh installs it (make test): absent, this fails loudly
import pytest

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Estimate
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from tests.harness import LocalBus, free_port, wait_until
from tests.support.processes import REPO, child_env

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]


def test_mavproxy_shows_and_draws_the_estimate(bus: LocalBus, tmp_path: Path) -> None:
    port = free_port(socket.SOCK_DGRAM)
    # ingest's udpout: its GCS heartbeat (1 Hz) shows MAVProxy's udpin master where the link's other end is
    ingest = bus.start("ingest", "rssiloc.services.ingest", "--mavlink", f"udpout:127.0.0.1:{port}",
                       "--gcs-report", "marker", "--vehicle", "v1")
    bus.wait_alive("ingest", proc=ingest)
    log = tmp_path / "mavproxy.log"
    with open(log, "wb") as out:
        mp = subprocess.Popen(
            [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}",
             "--load-module=rssiloc,tests.support.mavproxy_mapprobe", f"--state-basedir={tmp_path}",
             "--default-modules=link,signing,log"],
            cwd=REPO, env=child_env(), stdin=subprocess.PIPE, stdout=out, stderr=subprocess.STDOUT,
            start_new_session=True)
    assert mp.stdin is not None
    me = Bus(bus.session)
    sent = [0]

    def text() -> str:
        return log.read_text(errors="replace")

    def heard(line: str) -> bool:
        if "Loaded module rssiloc" in text():
            est = Estimate(t_ns=1_750_000_000 * 10**9 + sent[0] * 10 * 10**9, vehicle="v1", channel=2, site="gcs",
                           method="ml", lat=35.72806709, lon=-78.69730398, n_samples=120, radius95_m=18.0)
            me.publish(keys.estimate("v1", 2, "gcs"), est)
            sent[0] += 1
        return line in text()

    try:
        first = "rssiloc ch2 (sysid 255): 35.728067,-78.697304 r95 18 m (new)"
        wait_until(lambda: heard(first), 90, lambda: f"MAVProxy never heard the estimate\n{text()[-3000:]}\n"
                   f"{ingest.log()[-1500:]}", watch=[ingest], poll_s=0.5)
        assert "mapprobe add SlipCircle rssiloc:255:2:circle layer=rssiloc at=(35.728067, -78.697304) " \
               "radius=18.0" in text()
        assert "mapprobe add SlipLabel rssiloc:255:2:label layer=rssiloc" in text()
        mp.stdin.write(b"rssiloc list\n")
        mp.stdin.flush()
        wait_until(lambda: "rssiloc ch2 sysid 255: 35.728067,-78.697304 r95 18 m" in text(), 30,
                   lambda: f"no listing\n{text()[-2000:]}", poll_s=0.2)
        mp.stdin.write(b"rssiloc clear\n")
        mp.stdin.flush()
        wait_until(lambda: "mapprobe remove rssiloc:255:2:circle" in text() and "rssiloc: cleared" in text(), 30,
                   lambda: f"not cleared\n{text()[-2000:]}", poll_s=0.2)
        assert "Traceback" not in text(), text()[-3000:]
        print(text()[-1500:])
    finally:
        mp.stdin.close()
        mp.terminate()
        try:
            mp.wait(10)
        except subprocess.TimeoutExpired:
            mp.kill()
            mp.wait(10)

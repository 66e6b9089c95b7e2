"""`rssiloc sensor` on SDR input as processes: rtl_power CSV through a FIFO (as `rtl_power ... | rssiloc sensor
--rtl-power -` would give it), raw cu8 IQ from a file (times from the sample count), and the flags refused before
anything opens."""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rssiloc.schemas import keys
from rssiloc.schemas.messages import ServiceStatus
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from tests.harness import REPO, Waiter, child_env, local_bus

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]
INT16_MAX = 2**15 - 1
LOCAL = ["--no-multicast-scouting"]  # the default peer on a loopback port: no router needed


def receiver() -> tuple[socket.socket, int]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(10)
    return s, s.getsockname()[1]


def scans_from(sock: socket.socket, n: int) -> list[Any]:
    parser = mavlink_dialect.load().MAVLink(None)
    out: list[Any] = []
    while len(out) < n:
        buf, _ = sock.recvfrom(2000)
        msg = parser.decode(bytearray(buf))
        if msg.get_type() == "RSSI_SCAN":
            out.append(msg)
    return out


def rtl_power_line(stamp: str, values: list[float]) -> str:
    """rtl_power's format: 433.0-434.0 MHz in 1024 bins of 976.56 Hz."""
    return f"{stamp}, 433000000, 434000000, 976.56, 2048, " + ", ".join(f"{v:.2f}" for v in values) + "\n"


def test_rtl_power_from_a_pipe(tmp_path: Path) -> None:
    """A FIFO, as `mkfifo p; rtl_power -f 433M:434M:1k -i 1 p & rssiloc sensor --rtl-power p` gives it: lines
    stamped on arrival, one window each, channel power integrated from the bins, --gain-offset-db added."""
    fifo = tmp_path / "rtl_power.fifo"
    os.mkfifo(fifo)
    sock, port = receiver()
    try:
        with local_bus(tmp_path) as bus:
            status = Waiter()
            Bus(bus.session).subscribe(keys.status("v1", "sensor"), ServiceStatus, status)
            bus.start("sensor", "rssiloc", "sensor", "--rtl-power", str(fifo), "--channel", "0=433.5M:25k",
                      "--channel", "3=433.2M:50k", "--gain-offset-db", "-20", "--window-s", "0.3",
                      "--status-period-s", "0.1", "--mavlink", f"udpout:127.0.0.1:{port}")
            bus.wait_alive("sensor")
            with open(fifo, "w") as pipe:
                for k in range(3):
                    values = [-50.0] * 1024
                    values[512] = -20.0 - k  # a tone in channel 0's band
                    pipe.write(rtl_power_line(f"2024-05-01, 09:00:0{k}", values))
                    pipe.write("garbage, not, rtl_power\n")
                    pipe.flush()
                    threading.Event().wait(0.45)  # rtl_power's pace: one sweep per interval
            scans = scans_from(sock, 3)
            assert status.wait(lambda: bool(status.items) and status.items[-1][1].counters.get("windows") == 3, 10)
            counters = status.items[-1][1].counters
    finally:
        sock.close()
    for k, m in enumerate(scans):
        want0 = 10 * math.log10(10 ** ((-20.0 - k) / 10) + (25_000 / 976.5625 - 1) * 1e-5) - 20.0
        assert m.rssi[0] == round(want0 * 100), (k, m.rssi[0], want0)
        assert m.rssi[3] == round((-50.0 + 10 * math.log10(50_000 / 976.5625) - 20.0) * 100)
        assert m.rssi[1] == INT16_MAX and m.lat == 2**31 - 1
    assert counters["rejected_garbage"] == 3 and counters["unit_dbm"] == 1 and counters["readings"] == 6
    assert counters["windows_host_clock"] == 3  # no autopilot on this link: the companion computer's clock


def test_iq_file_tone_power_and_sample_clock(tmp_path: Path) -> None:
    fs = 2.4e6  # centred on 433.92 MHz: the tone at +150 kHz is in channel 0 (434.07 MHz)
    n = round(fs * 2.0)  # two seconds: twenty 0.1 s readings in three 1 s windows
    rng = np.random.default_rng(5)
    t = np.arange(n) / fs
    x = 0.1 * np.exp(2j * np.pi * 150e3 * t) + 0.05 / math.sqrt(2) * (rng.standard_normal(n)
                                                                        + 1j * rng.standard_normal(n))
    iq = np.empty(2 * n)
    iq[0::2], iq[1::2] = x.real, x.imag
    path = tmp_path / "capture.cu8"
    path.write_bytes(np.clip(np.round(iq * 127.5 + 127.5), 0, 255).astype(np.uint8).tobytes())
    sock, port = receiver()
    done = subprocess.run(
        [sys.executable, "-m", "rssiloc", "sensor", "--iq", str(path), "--sample-rate", "2.4M", "--center-freq",
         "433.92M", "--channel", "0=434.07M:25k", "--channel", "1=433.42M:25k", "--reduce", "mean",
         "--start-time", "2024-05-01T09:00:00Z", "--mavlink", f"udpout:127.0.0.1:{port}", *LOCAL],
        cwd=REPO, env=child_env(), capture_output=True, text=True, timeout=40, stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stderr
    try:
        scans = scans_from(sock, 3)
    finally:
        sock.close()
    tone = 10 * math.log10(0.01 + 0.05**2 * 25e3 / fs)
    noise = 10 * math.log10(0.05**2 * 25e3 / fs)
    for m in scans:
        assert abs(m.rssi[0] / 100 - tone) < 0.5 and abs(m.rssi[1] / 100 - noise) < 0.5
    # each reading's time is its period's middle by the sample count; a window's, the mean of its readings'; the
    # grid starts half a window before the first reading
    period = 234 * 1024 / fs
    middles = (np.arange(n // (234 * 1024)) + 0.5) * period
    window = np.floor(middles - (middles[0] - 0.5)).astype(int)
    want = [middles[window == w].mean() for w in range(3)]
    t0_us = 1_714_554_000 * 10**6
    assert [(m.time_usec - t0_us) / 1e6 for m in scans] == pytest.approx(want, abs=1e-5)
    assert "'unit_dbfs': 1" in done.stderr


@pytest.mark.parametrize("flags", [
    ["--iq", "x.cu8"], ["--rtl-power", "-"],
    ["--rtl-power", "-", "--channel", "0=433M:25k", "--channel", "0=434M:25k", "--mavlink", "udpout:1.2.3.4:5"],
    ["--iq", "-", "--channel", "0=440M:25k", "--center-freq", "433.92M", "--mavlink", "udpout:1.2.3.4:5"],
    ["--serial", "/dev/ttyUSB0", "--line-format", "{power}", "--mavlink", "udpout:1.2.3.4:5"],
    ["--serial", "/dev/ttyUSB0,12", "--mavlink", "udpout:1.2.3.4:5"],
    ["--sdr", "rtlsdr", "--channel", "0=433.92M:25k", "--center-freq", "433.92M", "--mavlink", "udpout:1.2.3.4:5"],
    ["--rtl-power", "/no/such/file", "--channel", "0=433M:25k", "--mavlink", "udpout:1.2.3.4:5"],
    ["--rtl-power", "-", "--channel", "0=433M:25k", "--mavlink", "udpout:1.2.3.4:5", "--csv-log", "/no/dir/x.csv"],
    ["--rtl-power", "-", "--channel", "0=433M:25k", "--mavlink", "udpout:1.2.3.4:5", "--csv-log", "."],
])
def test_bad_flags_exit_2_with_one_line(flags: list[str], tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-m", "rssiloc", "sensor", *flags, *LOCAL], cwd=tmp_path,
                          env=child_env(), capture_output=True, text=True, timeout=30, stdin=subprocess.DEVNULL)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and done.stderr.startswith("rssiloc sensor: error: "), done.stderr


def test_hostile_files_are_counted_never_fatal(tmp_path: Path) -> None:
    """Random bytes as rtl_power CSV, a 1999 date, NaN/inf/huge complex64 samples: exit 0 at the end, no traceback."""
    rng = np.random.default_rng(9)
    csv = tmp_path / "noise.csv"
    csv.write_bytes(rng.integers(0, 256, 200_000, dtype=np.uint8).tobytes() + b"\n"
                    + rtl_power_line("1999-12-31, 23:59:59", [-50.0] * 1024).encode()
                    + rtl_power_line("2024-05-01, 09:00:00", [float("nan")] * 1024).encode())
    cf32 = tmp_path / "bad.cf32"
    x = (rng.standard_normal(2_400_000) * 1e30).astype(np.complex64)
    x[::1000] = np.nan
    x[1::1000] = np.inf
    cf32.write_bytes(x.tobytes() + b"\x01\x02\x03")  # and a trailing partial sample
    sock, port = receiver()
    try:
        for flags, counted in ((["--rtl-power", str(csv), "--channel", "0=433.5M:25k"],
                                ["'rejected_garbage'", "'rejected_bad_time': 1"]),
                               (["--iq", str(cf32), "--center-freq", "433.92M", "--channel", "0=434.0M:25k"],
                                ["'rejected_nan': 10", "'partial_samples': 1"])):
            done = subprocess.run([sys.executable, "-m", "rssiloc", "sensor", *flags, "--mavlink",
                                   f"udpout:127.0.0.1:{port}", *LOCAL], cwd=REPO, env=child_env(),
                                  capture_output=True, text=True, timeout=40, stdin=subprocess.DEVNULL)
            assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr[-3000:]
            exit_line = done.stderr.split("counters at exit: ")[1]
            assert all(c in exit_line for c in counted), exit_line
    finally:
        sock.close()

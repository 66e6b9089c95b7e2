"""ArduPilot SITL (the real flight code, built from source: ../shared/sitl/README.md) for tests: found, started on
free loopback ports in a directory of its own, stopped. A test that needs it skips, saying where the binary is
expected, on a machine without it (RSSILOC_SITL names another directory)."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DEFAULT_DIR = REPO.parent / "shared" / "sitl"
BASE_PORT = 5760  # SERIAL0 of instance 0; instance N serves 5760 + 10 N
HOME = "35.7275,-78.6960,100,0"  # AERPAW's Lake Wheeler field: lat, lon, alt MSL m, heading deg


def sitl_dir() -> Path:
    return Path(os.environ.get("RSSILOC_SITL", DEFAULT_DIR))


def binary(vehicle: str = "arducopter") -> Path:
    """The SITL binary, or skip the test saying where it is expected."""
    path = sitl_dir() / vehicle
    if not os.access(path, os.X_OK):
        pytest.skip(f"ArduPilot SITL not found: expected {path} (set RSSILOC_SITL to its directory)")
    return path


def free_instance() -> int:
    """An instance number whose SERIAL0..2 ports are free on loopback."""
    for n in range(20, 200):
        ports = [BASE_PORT + 10 * n + k for k in (0, 2, 3)]
        with contextlib.ExitStack() as stack:
            try:
                for p in ports:
                    s = stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_STREAM))
                    s.bind(("127.0.0.1", p))
            except OSError:
                continue
        return n
    raise RuntimeError("no free SITL instance ports")


@dataclass
class Sitl:
    proc: subprocess.Popen[bytes]
    port: int  # SERIAL0's TCP port: tcp:127.0.0.1:<port> (SITL runs once a client is on it)
    log_path: Path

    @property
    def serial2(self) -> int:
        """SERIAL2's TCP port: a second client (the radio world)."""
        return self.port + 3

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")


@contextlib.contextmanager
def sitl(tmp: Path, vehicle: str = "arducopter", speedup: float = 5.0, home: str = HOME,
         serial1: str | None = None) -> Iterator[Sitl]:
    """Run SITL in tmp (it writes eeprom.bin and logs/ there); stopped on exit. `home` "lat,lon,alt MSL m,heading";
    `serial1` e.g. "udpclient:127.0.0.1:14550" (SERIAL1 over UDP, to ingest) instead of TCP port + 2."""
    exe = binary(vehicle)
    params = sitl_dir() / ("copter.parm" if vehicle == "arducopter" else "plane.parm")
    n = free_instance()
    tmp.mkdir(parents=True, exist_ok=True)
    log_path = tmp / "sitl.log"
    with open(log_path, "wb") as out:
        proc = subprocess.Popen([str(exe), "--model", "+" if vehicle == "arducopter" else "plane",
                                 "--speedup", str(speedup), "--defaults", str(params), "-I", str(n), "--wipe",
                                 "--home", home, *(["--serial1", serial1] if serial1 else [])],
                                cwd=tmp, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)
    try:
        yield Sitl(proc, BASE_PORT + 10 * n, log_path)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)

"""Integration-test harness: a real Zenoh router on loopback, services as real subprocesses, readiness by liveliness.

Everything runs with multicast and gossip scouting off and explicit `tcp/127.0.0.1:<free port>` endpoints, so
nothing leaks outside the test. Processes start in their own session (`start_new_session=True`) and are always
stopped (SIGTERM, then SIGKILL) by the fixtures.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

REPO = Path(__file__).resolve().parents[1]
ZENOH_FLAGS = ("--no-multicast-scouting",)


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(REPO) + os.pathsep + e.get("PYTHONPATH", "")
    e.setdefault("OMP_NUM_THREADS", "1")
    e["PYTHONUNBUFFERED"] = "1"
    return e


def client_config(endpoint: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    # Block in zenoh.open() until the router accepts: readiness by connection, not by sleep.
    conf.insert_json5("connect/timeout_ms", '{"client": 10000}')
    conf.insert_json5("connect/exit_on_failure", '{"client": true}')
    return conf


@dataclass
class Proc:
    """A service started as a subprocess; output goes to a log file for post-mortems."""

    name: str
    popen: subprocess.Popen[bytes]
    log_path: Path

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def stop(self, timeout: float = 15.0) -> int:
        if self.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.popen.pid, signal.SIGTERM)
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait(5)
        return int(self.popen.returncode)


def spawn(name: str, argv: Sequence[str], log_dir: Path) -> Proc:
    log_path = log_dir / f"{name}.log"
    with open(log_path, "wb") as out:
        popen = subprocess.Popen(
            [sys.executable, "-m", *argv], cwd=REPO, env=env(), stdout=out, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, start_new_session=True,
        )
    return Proc(name, popen, log_path)


@dataclass
class LocalBus:
    """A router on loopback, a client session of the test's own, and the processes started on it."""

    endpoint: str
    log_dir: Path
    router: Proc
    session: zenoh.Session
    procs: list[Proc] = field(default_factory=list)
    _alive: set[str] = field(default_factory=set)
    _cond: threading.Condition = field(default_factory=threading.Condition)

    def client_flags(self) -> list[str]:
        return ["--mode", "client", "--connect", self.endpoint, *ZENOH_FLAGS]

    def start(self, name: str, module: str, *args: str) -> Proc:
        """Start `python -m module args` as a client of the router."""
        proc = spawn(name, [module, *args, *self.client_flags()], self.log_dir)
        self.procs.append(proc)
        return proc

    def on_liveliness(self, sample: zenoh.Sample) -> None:
        with self._cond:
            key = str(sample.key_expr)
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(key)
            else:
                self._alive.discard(key)
            self._cond.notify_all()

    def wait_alive(self, service: str, count: int = 1, timeout: float = 30.0, proc: Proc | None = None) -> list[str]:
        """Wait until `count` liveliness tokens rssiloc/alive/{service}/* exist; fail fast if `proc` died."""
        prefix = f"rssiloc/alive/{service}/"
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                found = sorted(k for k in self._alive if k.startswith(prefix))
                if len(found) >= count:
                    return found
                if proc is not None and proc.popen.poll() is not None:
                    raise RuntimeError(f"{proc.name} exited with {proc.popen.returncode}:\n{proc.log()}")
                left = deadline - time.monotonic()
                if left <= 0:
                    logs = "\n".join(f"--- {p.name}\n{p.log()}" for p in self.procs)
                    raise TimeoutError(f"no liveliness for {service} after {timeout}s; alive={self._alive}\n{logs}")
                self._cond.wait(min(left, 0.2))

    def close(self) -> None:
        for proc in reversed(self.procs):
            proc.stop()
        with contextlib.suppress(Exception):
            self.session.close()
        self.router.stop()


@contextlib.contextmanager
def local_bus(log_dir: Path) -> Iterator[LocalBus]:
    """A router on a free loopback port, the test's client session connected to it, liveliness watched."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = spawn("router", ["services.runtime.router", "--listen", endpoint, *ZENOH_FLAGS], log_dir)
    try:
        session = zenoh.open(client_config(endpoint))
    except Exception:
        router.stop()
        raise RuntimeError(f"router did not come up on {endpoint}:\n{router.log()}") from None
    bus = LocalBus(endpoint, log_dir, router, session)
    session.liveliness().declare_subscriber("rssiloc/alive/**", bus.on_liveliness, history=True)
    try:
        yield bus
    finally:
        bus.close()

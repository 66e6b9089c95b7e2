"""Run rssiloc services as child processes on one loopback bus, and know when they are ready.

Used by `rssiloc demo` (and, through tests/harness.py, by the integration tests): a router on a free port, services
as clients of it, each in its own process session (so a stop reaches its children too), readiness by liveliness
tokens, never by sleeping. Nothing here assumes a checkout: children are `python -m rssiloc...` of the same
interpreter, in the caller's directory; the tests' harness runs them from the checkout instead (LocalBus.cwd,
LocalBus.python_path).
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
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Self

import zenoh

from rssiloc.schemas import keys

LOCAL_FLAGS = ("--no-multicast-scouting",)


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port on 127.0.0.1 that was free a moment ago (TCP by default, socket.SOCK_DGRAM for UDP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def child_env(python_path: Sequence[str | Path] = ()) -> dict[str, str]:
    """The environment of a child: this one, with `python_path` prepended to PYTHONPATH (none by default)."""
    env = dict(os.environ)
    if python_path:
        env["PYTHONPATH"] = os.pathsep.join([*map(str, python_path), env.get("PYTHONPATH", "")])
    env.setdefault("OMP_NUM_THREADS", "1")  # two shared cores: BLAS/OpenMP oversubscription is ruinous
    env["PYTHONUNBUFFERED"] = "1"
    return env


def client_config(endpoint: str, wait_ms: int = 10_000) -> zenoh.Config:
    """A client session of `endpoint` with no scouting; zenoh.open() waits up to `wait_ms` for the router."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("connect/timeout_ms", json.dumps({"client": wait_ms}))
    conf.insert_json5("connect/exit_on_failure", '{"client": true}')
    return conf


@dataclass
class Proc:
    """A child process whose output goes to a log file."""

    name: str
    popen: subprocess.Popen[bytes]
    log_path: Path

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def running(self) -> bool:
        return self.popen.poll() is None

    def wait(self, timeout: float) -> int:
        return int(self.popen.wait(timeout))

    def signal(self, signum: int) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.popen.pid, signum)

    def stop(self, timeout: float = 15.0) -> int:
        """SIGTERM (a clean stop: files finished), then SIGKILL if it does not exit within `timeout`."""
        if self.running():
            self.signal(signal.SIGTERM)
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                self.signal(signal.SIGUSR1)  # services dump their threads' stacks into the log (service.py)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    self.popen.wait(1.0)
                self.signal(signal.SIGKILL)
                self.popen.wait(5)
        return int(self.popen.returncode)


def spawn(name: str, argv: Sequence[str], log_dir: Path, *, cwd: Path | None = None,
          env: dict[str, str] | None = None) -> Proc:
    """Start `python -m argv...` in its own session, output to `log_dir/name.log`; in `cwd` (None: this process's)
    with `env` (None: child_env())."""
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f"{name}.log"
    with open(log_path, "wb") as out:
        popen = subprocess.Popen(
            [sys.executable, "-m", *argv], cwd=cwd, env=child_env() if env is None else env, stdout=out,
            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
        )
    return Proc(name, popen, log_path)


@dataclass
class LivelinessWatch:
    """Tracks rssiloc/alive/** tokens seen by a session."""

    alive: set[str] = field(default_factory=set)
    cond: threading.Condition = field(default_factory=threading.Condition)

    def attach(self, session: zenoh.Session) -> object:
        return session.liveliness().declare_subscriber(f"{keys.ALIVE_PREFIX}/**", self.on_sample, history=True)

    def on_sample(self, sample: zenoh.Sample) -> None:
        with self.cond:
            key = str(sample.key_expr)
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(key)
            else:
                self.alive.discard(key)
            self.cond.notify_all()

    def wait(self, service: str, count: int = 1, timeout: float = 30.0, watch: Sequence[Proc] = ()) -> list[str]:
        """Wait for `count` tokens of `service`; raise at once if a watched process exits, or on timeout."""
        prefix = f"{keys.ALIVE_PREFIX}/{service}/"
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                found = sorted(k for k in self.alive if k.startswith(prefix))
                if len(found) >= count:
                    return found
                for proc in watch:
                    if not proc.running():
                        raise RuntimeError(f"{proc.name} exited with {proc.popen.returncode}:\n{proc.log()}")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no liveliness token for {service!r} within {timeout} s")
                self.cond.wait(min(left, 0.2))


@dataclass
class LocalBus:
    """A router on a loopback port, a client session of the caller's own, and the services started on it.
    Children run in `cwd` (None: the caller's) with `python_path` prepended to PYTHONPATH (class settings)."""

    cwd: ClassVar[Path | None] = None
    python_path: ClassVar[tuple[str, ...]] = ()

    endpoint: str
    log_dir: Path
    router: Proc
    session: zenoh.Session
    watch: LivelinessWatch
    procs: list[Proc] = field(default_factory=list)

    @classmethod
    def start_router(cls, log_dir: Path) -> Self:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        router = cls.spawn("router", ["rssiloc.services.runtime.bus.router", "--listen", endpoint, *LOCAL_FLAGS],
                           log_dir)
        try:
            session = zenoh.open(client_config(endpoint))
        except Exception:
            router.stop()
            raise RuntimeError(f"router did not come up on {endpoint}:\n{router.log()}") from None
        watch = LivelinessWatch()
        watch.attach(session)
        return cls(endpoint, log_dir, router, session, watch)

    @classmethod
    def spawn(cls, name: str, argv: Sequence[str], log_dir: Path) -> Proc:
        """`spawn` with this bus's working directory and PYTHONPATH."""
        return spawn(name, argv, log_dir, cwd=cls.cwd, env=child_env(cls.python_path))

    def client_flags(self) -> list[str]:
        return ["--mode", "client", "--connect", self.endpoint, *LOCAL_FLAGS]

    def start(self, name: str, module: str, *args: str) -> Proc:
        """Start `python -m module args...` as a client of the router."""
        proc = self.spawn(name, [module, *args, *self.client_flags()], self.log_dir)
        self.procs.append(proc)
        return proc

    def wait_alive(self, service: str, count: int = 1, timeout: float = 30.0, proc: Proc | None = None) -> list[str]:
        watched = [proc] if proc is not None else list(self.procs)
        try:
            return self.watch.wait(service, count, timeout, watched)
        except TimeoutError as exc:
            logs = "\n".join(f"--- {p.name}\n{p.log()}" for p in self.procs)
            raise TimeoutError(f"{exc}; alive={sorted(self.watch.alive)}\n{logs}") from None

    def close(self) -> None:
        for proc in reversed(self.procs):
            proc.stop()
        with contextlib.suppress(Exception):
            self.session.close()
        self.router.stop()

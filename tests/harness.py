"""Integration-test harness: the loopback bus of services/runtime/bus/processes.py (run from the checkout:
tests/support/processes.py), as a context manager.

A real Zenoh router on `tcp/127.0.0.1:<free port>`, multicast and gossip scouting off, services as real subprocesses
(`start_new_session=True`, always stopped), readiness by liveliness tokens.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from rssiloc.schemas import keys
from rssiloc.schemas.messages import ServiceStatus
from rssiloc.services.runtime.bus.processes import Proc, client_config, free_port
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from tests.support.processes import REPO, LocalBus, child_env, spawn

__all__ = ["REPO", "LocalBus", "Proc", "Waiter", "child_env", "client_config", "free_port", "local_bus", "spawn",
           "start_recorder", "wait_on", "wait_until"]


class Waiter:
    """A bus callback `(key, msg)` that keeps what it receives; `wait(pred, timeout)` blocks until pred() holds."""

    def __init__(self) -> None:
        self.items: list[tuple[str, Any]] = []
        self.cond = threading.Condition()

    def __call__(self, key: str, msg: Any) -> None:
        with self.cond:
            self.items.append((key, msg))
            self.cond.notify_all()

    def wait(self, predicate: Callable[[], bool], timeout: float) -> bool:
        return wait_on(self.cond, predicate, timeout)


def wait_on(cond: threading.Condition, predicate: Callable[[], bool], timeout: float) -> bool:
    """Block on `cond` (notified by a bus callback) until predicate() holds; False at the deadline."""
    deadline = time.monotonic() + timeout
    with cond:
        while not predicate():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            cond.wait(left)
        return True


def wait_until(predicate: Callable[[], bool], timeout: float, what: Callable[[], str] | str,
               watch: Sequence[Proc] = (), poll_s: float = 0.05) -> None:
    """Poll something that cannot notify (a child's log file, a counter) until it holds; raise at once if a watched
    process died, and TimeoutError(what) at the deadline."""
    deadline = time.monotonic() + timeout
    while not predicate():
        for p in watch:
            if not p.running():
                raise RuntimeError(f"{p.name} exited with {p.popen.returncode}:\n{p.log()[-4000:]}")
        if time.monotonic() > deadline:
            raise TimeoutError(what() if callable(what) else what)
        time.sleep(poll_s)


@contextlib.contextmanager
def local_bus(log_dir: Path) -> Iterator[LocalBus]:
    bus = LocalBus.start_router(log_dir)
    try:
        yield bus
    finally:
        bus.close()


def start_recorder(bus: LocalBus, out: Path, *flags: str) -> tuple[Proc, Bus, Waiter]:
    """A recorder process writing `out` (status every 0.2 s, extra `flags`), ready; the test's own Bus on the
    harness session, and a Waiter on the recorder's status messages (its counters)."""
    recorder = bus.start("recorder", "rssiloc.services.recorder", "--out", str(out), "--status-period-s", "0.2", *flags)
    bus.wait_alive("recorder", proc=recorder)
    me = Bus(bus.session)
    status = Waiter()
    me.subscribe(keys.status("all", "recorder"), ServiceStatus, status)
    return recorder, me, status

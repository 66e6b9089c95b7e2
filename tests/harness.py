"""Integration-test harness: the loopback bus of services/runtime/processes.py, as a context manager.

A real Zenoh router on `tcp/127.0.0.1:<free port>`, multicast and gossip scouting off, services as real subprocesses
(`start_new_session=True`, always stopped), readiness by liveliness tokens.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

from services.runtime.processes import REPO, LocalBus, Proc, client_config, free_port, spawn

__all__ = ["REPO", "LocalBus", "Proc", "client_config", "free_port", "local_bus", "spawn"]


@contextlib.contextmanager
def local_bus(log_dir: Path) -> Iterator[LocalBus]:
    bus = LocalBus.start_router(log_dir)
    try:
        yield bus
    finally:
        bus.close()

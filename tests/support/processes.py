"""The product's process runner (rssiloc.services.runtime.bus.processes) as the tests use it: children run from the
checkout (working directory and PYTHONPATH = the repository), so `python -m tests.e2e...` helpers and relative
paths resolve as they do in the tests themselves."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from rssiloc.services.runtime.bus import processes
from rssiloc.services.runtime.bus.processes import Proc

REPO = Path(__file__).resolve().parents[2]


def child_env() -> dict[str, str]:
    """A child's environment with the checkout first on PYTHONPATH."""
    return processes.child_env((str(REPO),))


def spawn(name: str, argv: Sequence[str], log_dir: Path) -> Proc:
    """`python -m argv...` from the checkout, in its own session, output to `log_dir/name.log`."""
    return processes.spawn(name, argv, log_dir, cwd=REPO, env=child_env())


class LocalBus(processes.LocalBus):
    """The loopback bus of rssiloc demo, its children run from the checkout."""

    cwd = REPO
    python_path = (str(REPO),)

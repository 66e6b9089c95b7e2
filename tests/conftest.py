from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.harness import LocalBus, local_bus


@pytest.fixture
def bus(tmp_path: Path) -> Iterator[LocalBus]:
    """A real Zenoh router on loopback and a client session of the test's own."""
    with local_bus(tmp_path) as b:
        yield b

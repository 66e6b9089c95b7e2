from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.harness import LocalBus, local_bus

E2E = Path(__file__).resolve().parent / "e2e"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Under pytest-xdist (`make test`), the network-namespace tests run on one worker, one after another: each
    builds two hosts and a shaped link, and their module fixtures fly one flight for several tests. Every
    hypothesis test is `slow` (the fuzzers are most of the unit suite's time): `make check` leaves them to `make
    test`."""
    for item in items:
        if Path(str(item.fspath)).is_relative_to(E2E):
            item.add_marker(pytest.mark.xdist_group("netns"))
        if getattr(getattr(item, "obj", None), "is_hypothesis_test", False):
            item.add_marker(pytest.mark.slow)


@pytest.fixture
def bus(tmp_path: Path) -> Iterator[LocalBus]:
    """A real Zenoh router on loopback and a client session of the test's own."""
    with local_bus(tmp_path) as b:
        yield b

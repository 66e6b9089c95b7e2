"""Named event counters: every rejection a service makes is counted by reason, logged, and published."""

from __future__ import annotations

import logging
from collections import Counter


class Counters:
    """Counts events by name and logs the first few of each rejection reason (then every 1000th)."""

    LOG_FIRST = 5

    def __init__(self, logger: logging.Logger) -> None:
        self._counts: Counter[str] = Counter()
        self._log = logger

    @property
    def log(self) -> logging.Logger:
        return self._log

    def add(self, name: str, n: int = 1) -> None:
        self._counts[name] += n

    def reject(self, reason: str, detail: str = "") -> None:
        """Count a rejected input under `rejected_<reason>` and log it (rate-limited)."""
        key = f"rejected_{reason}"
        self._counts[key] += 1
        count = self._counts[key]
        if count <= self.LOG_FIRST or count % 1000 == 0:
            self._log.warning("rejected (%s, #%d): %s", reason, count, detail)

    def __getitem__(self, name: str) -> int:
        return self._counts[name]

    def snapshot(self) -> dict[str, int]:
        return dict(self._counts)

    def rejected_total(self) -> int:
        return sum(v for k, v in self._counts.items() if k.startswith("rejected_"))

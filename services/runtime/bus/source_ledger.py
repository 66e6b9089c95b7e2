"""Which subscriber hands on each publisher's samples, and the newest it handed on: each sample once, in order.

zenoh-ext's AdvancedSubscriber fetches history in order only in its first query: it holds live samples back until
that query is answered. A publisher that appears later, or re-appears after a link outage before anything of it
was received, gets a history query of its own, but its live samples are then delivered at once, and every cached
sample older than the first live one is dropped without a miss being reported. Measured in
tests/integration/test_history_late_publisher.py's scenario: a subscriber linked to a publisher that already had
~100 cached samples lost all of them in 1 run of 4; a GCS estimator restarted just before a 30 s radio outage kept
28 of 500 samples (tests/e2e/test_netns_link.py, 1 fresh-clone run of 5).

services/runtime/bus/history_subscriber.py gives each publisher a subscriber of its own, declared once the
publisher is known, whose first query does hold live samples back. This ledger is the pure part: each publisher
(source) is owned by the subscriber declared for it (its claim), only the owner's samples of it pass, and sequence
numbers only rise. What another subscriber saw of a publisher before its owner handed anything on is held, and goes
first when it is older than the owner's first sample (a cache of depth 1 holds only the newest of two estimates
published together).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Source", "SourceLedger", "source_of_token"]

Source = tuple[str, int]  # (zenoh id as hex, entity id) of a publisher: its EntityGlobalId
MAX_HELD = 10_000  # samples held per publisher while its own subscriber is being declared (its cache's depth: 3600)
ADV_PUB = "/@adv/pub/"  # zenoh-ext's liveliness token of an AdvancedPublisher: {key}/@adv/pub/{zid}/{eid}/...


def source_of_token(key: str) -> tuple[str, Source] | None:
    """(the publisher's key, the publisher) an AdvancedPublisher liveliness token names; None for another key (or a
    timestamped source, which has no entity id)."""
    prefix, sep, rest = key.partition(ADV_PUB)
    parts = rest.split("/")
    if not sep or len(parts) < 2 or not parts[1].isdigit():
        return None
    return prefix, (parts[0], int(parts[1]))


@dataclass
class _Entry:
    owner: str
    last: int | None = None  # newest sequence number handed on; None: nothing yet
    held: dict[int, Any] = field(default_factory=dict)  # sn -> sample seen elsewhere while the owner had none
    cached: int | None = None  # the newest sequence number in the publisher's cache before the owner was declared


class SourceLedger:
    """Owner, newest handed-on sequence number and held samples per publisher. Thread-safe: zenoh calls in from its
    threads."""

    def __init__(self, max_held: int = MAX_HELD) -> None:
        self._entries: dict[Source, _Entry] = {}
        self._lock = threading.Lock()
        self.max_held = max_held

    def admit(self, owner: str, source: Source, sn: int, item: Any) -> list[Any] | None:
        """What to hand on, in order, now that subscriber `owner` brings sample `sn` (`item`) of `source`: only the
        samples of the subscriber that claimed the publisher pass, each newer than the last. With the owner's first
        sample go the held samples older than it (a cache too shallow to still hold them). None when the owner's
        first sample is newer than the newest its publisher's cache held before the owner was declared: the owner
        lost that history (zenoh-ext delivers a live sample first when one arrives while its first query is out and
        recovery is on); the sample is held, and the publisher wants a new owner."""
        with self._lock:
            entry = self._entries.get(source)
            if entry is None or entry.owner != owner or (entry.last is not None and sn <= entry.last):
                return []
            if entry.last is None and entry.cached is not None and sn > entry.cached:
                entry.held[sn] = item  # the owner lost the history its cache held (`history_lost`)
                return None
            out = [entry.held[k] for k in sorted(entry.held) if k < sn] if entry.last is None else []
            entry.held.clear()
            entry.last = sn
            return [*out, item]

    def hold(self, source: Source, sn: int, item: Any) -> bool:
        """Keep sample `sn` (`item`) of `source`, seen by a subscriber other than its owner before the owner handed
        anything on; True if kept. The oldest goes beyond `max_held`."""
        with self._lock:
            entry = self._entries.get(source)
            if entry is None or entry.last is not None:
                return False
            entry.held[sn] = item
            if len(entry.held) > self.max_held:
                del entry.held[min(entry.held)]
            return True

    def claim_if_empty(self, source: Source, owner: str) -> bool:
        """Give `source` to `owner` when nothing of it has been handed on yet (its history is still to come); True
        if it was given. What was held stays held."""
        with self._lock:
            entry = self._entries.get(source)
            if entry is not None and entry.last is not None:
                return False
            if entry is None:
                self._entries[source] = _Entry(owner)
            else:
                entry.owner, entry.cached = owner, None
            return True

    def cached(self, source: Source, owner: str, sn: int | None) -> None:
        """Note the newest sequence number `sn` the cache of `source` held before its owner `owner` was declared."""
        with self._lock:
            entry = self._entries.get(source)
            if entry is not None and entry.owner == owner:
                entry.cached = sn

    def owner(self, source: Source) -> str | None:
        """The subscriber that owns `source`, None if none yet."""
        with self._lock:
            entry = self._entries.get(source)
            return None if entry is None else entry.owner

    def owners(self) -> set[str]:
        """Every subscriber that owns a publisher."""
        with self._lock:
            return {entry.owner for entry in self._entries.values()}

    def delivered(self, source: Source) -> int | None:
        """The newest sequence number of `source` handed on, None if none."""
        with self._lock:
            entry = self._entries.get(source)
            return None if entry is None else entry.last

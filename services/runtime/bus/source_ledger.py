"""Which subscriber hands on each publisher's samples, and the newest it handed on: each sample once, in order.

zenoh-ext's AdvancedSubscriber fetches history in order only in its first query: it holds live samples back until
that query is answered. A publisher that appears later, or re-appears after a link outage before anything of it
was received, gets a history query of its own, but its live samples are then delivered at once, and every cached
sample older than the first live one is dropped without a miss being reported. Measured in
tests/integration/test_history_late_publisher.py's scenario: a subscriber linked to a publisher that already had
~100 cached samples lost all of them in 3 runs of 3 of that test (6 link-ups each); a GCS estimator restarted just
before a 30 s radio outage kept 28 of 500 samples (tests/e2e/test_netns_link.py, 1 fresh-clone run of 5).

services/runtime/bus/history_subscriber.py gives each publisher a subscriber of its own, declared once the
publisher is known, whose first query does hold live samples back. This ledger is the pure part: each publisher
(source) is owned by the subscriber declared for it (its claim); sequence numbers only rise; a sample passes at its
turn in the sequence whoever brings it, the owner's pass with their gaps, and another subscriber's out of turn are
held until their turn.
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
    held: dict[int, Any] = field(default_factory=dict)  # sn -> sample seen out of order, kept until its turn
    cached: int | None = None  # the newest sequence number in the publisher's cache before the owner was declared
    started: bool = False  # the owner has brought a sample (a copy of one handed on too)
    unreported: int = 0  # samples skipped by an owner's first sample after others were handed on: missed


class SourceLedger:
    """Owner, newest handed-on sequence number and held samples per publisher. Thread-safe: zenoh calls in from its
    threads."""

    def __init__(self, max_held: int = MAX_HELD) -> None:
        self._entries: dict[Source, _Entry] = {}
        self._lock = threading.Lock()
        self.max_held = max_held

    def admit(self, by: str, source: Source, sn: int, item: Any) -> list[Any] | None:
        """What to hand on, in order, now that subscriber `by` brings sample `sn` (`item`) of a claimed `source`.

        The next in sequence (0, a publisher's first, when nothing was handed on) passes whoever brings it: nothing
        can come before it. The owner's samples pass too, gaps and all (its zenoh-ext recovery decided them), and
        with its first one go the held samples older than it (a cache too shallow to still hold them). Another
        subscriber's sample out of sequence is held until its turn. After each, the held samples that now follow
        in sequence go too. None when the owner's very first sample leaves a gap and is newer than the newest its
        publisher's cache held before the owner was declared: the owner lost that history (zenoh-ext delivers a
        live sample first when one arrives while its first query is out and recovery is on); the sample is held,
        and the publisher wants a new owner (`claim(..., only_if_empty=False)`)."""
        with self._lock:
            entry = self._entries.get(source)
            if entry is None:
                return []
            expected = 0 if entry.last is None else entry.last + 1
            first = by == entry.owner and not entry.started
            entry.started = entry.started or by == entry.owner
            if sn < expected:
                return []
            out: list[Any] = []
            if first and sn > expected:
                if entry.cached is not None and sn > entry.cached:
                    entry.started = False
                    self._hold(entry, sn, item)
                    return None
                out = [entry.held.pop(k) for k in sorted(entry.held) if k < sn]
                if entry.last is not None:  # a new owner's history starts past what was handed on: no zenoh-ext
                    entry.unreported += sn - expected - len(out)  # miss report covers that gap
            elif by != entry.owner and sn > expected:
                self._hold(entry, sn, item)
                return []
            entry.held.pop(sn, None)
            entry.last = sn
            out.append(item)
            while entry.last + 1 in entry.held:
                entry.last += 1
                out.append(entry.held.pop(entry.last))
            return out

    def _hold(self, entry: _Entry, sn: int, item: Any) -> None:
        entry.held[sn] = item
        if len(entry.held) > self.max_held:  # the oldest goes
            del entry.held[min(entry.held)]

    def claim_if_empty(self, source: Source, owner: str) -> bool:
        """Give `source` to `owner` when nothing of it has been handed on yet (its history is still to come); True
        if it was given. What was held stays held."""
        return self.claim(source, owner, only_if_empty=True)

    def claim(self, source: Source, owner: str, only_if_empty: bool) -> bool:
        """Give `source` to `owner` (when `only_if_empty`, only while nothing of it was handed on); True if given."""
        with self._lock:
            entry = self._entries.get(source)
            if only_if_empty and entry is not None and entry.last is not None:
                return False
            if entry is None:
                self._entries[source] = _Entry(owner)
            else:
                entry.owner, entry.cached, entry.started = owner, None, False
            return True

    def take_unreported(self, source: Source) -> int:
        """Samples of `source` skipped without a miss report since last asked (see `_Entry.unreported`)."""
        with self._lock:
            entry = self._entries.get(source)
            if entry is None:
                return 0
            n, entry.unreported = entry.unreported, 0
            return n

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

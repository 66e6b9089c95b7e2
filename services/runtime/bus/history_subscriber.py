"""A subscription with history that loses no cached sample of any publisher, early or late (source_ledger.py: why).

zenoh-ext's AdvancedSubscriber puts a publisher's cached samples before its live ones only for the publishers its
first query reaches. So each AdvancedPublisher on the expression is given an AdvancedSubscriber of its own, on its
key, declared once the publisher is known: by its liveliness token (zenoh-ext's publisher detection; those present
at the start too), or by a first sample that came ahead of the token. The token can also arrive before the route to
the publisher's cache, and a history query sent then finds nothing: the publisher's subscriber is declared once the
cache answers a probe. A plain subscriber on the expression passes the samples of plain publishers and notices
unknown ones; the ledger hands on each AdvancedPublisher's samples once, in sequence order: from whichever
subscriber brings the next in sequence (a new publisher's first samples at once, even if it is gone before its own
subscriber is up), and with its gaps as its own subscriber recovers or reports them (heartbeats, when `recover`).
"""

from __future__ import annotations

import functools
import itertools
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from types import SimpleNamespace
from typing import Any

import zenoh
import zenoh.ext as zext

from rssiloc.services.runtime.bus.source_ledger import ADV_PUB, Source, SourceLedger, source_of_token

__all__ = ["HistorySubscriber"]

log = logging.getLogger(__name__)
CACHE_WAIT_S = 10.0  # how long a new publisher's cache may take to become reachable (zenoh-ext's query timeout)
CACHE_PROBE_S = 1.0  # one probe's timeout (s)
CACHE_POLL_S = 0.05  # between probes that found nothing
WHOLE = "*"  # the expression's plain subscriber, in the ledger (a publisher's own subscriber is named key#n)
ATTEMPTS = 3  # subscribers declared for one publisher's history before its first sample is taken as it comes


@dataclass(frozen=True)
class Wanted:
    """A subscriber to declare for `source`, a publisher on `key` whose cache answers on `cache_key`."""

    owner: str
    key: str
    cache_key: str
    source: Source
    attempt: int = 1


def source_id(entity: Any) -> Source:
    """(zid hex, eid) of a zenoh EntityGlobalId."""
    return str(entity.zid), int(entity.eid)


class HistorySubscriber:
    """History and recovery on `key_expr` for `callback(sample)`; `on_miss(miss)` for samples a publisher's
    subscriber saw missing and could not recover. `undeclare()` ends it."""

    def __init__(self, session: zenoh.Session, key_expr: str, callback: Callable[[zenoh.Sample], None],
                 on_miss: Callable[[Any], None], recover: bool) -> None:
        self._session, self._callback, self._on_miss, self._recover = session, callback, on_miss, recover
        self._ledger = SourceLedger()
        self._owners: dict[str, list[Any]] = {}  # owner name -> its AdvancedSubscriber and miss listener
        self._pending: dict[str, Wanted] = {}  # owner name -> what it was declared for, while it owns it
        self._serial = itertools.count(1)
        self._lock = threading.Lock()  # declarations and undeclarations
        self._pending_lock = threading.Lock()
        self._wanted: queue.SimpleQueue[Wanted | None] = queue.SimpleQueue()
        self._closed = False
        self._worker = threading.Thread(target=self._declare_wanted, name=f"history {key_expr}", daemon=True)
        self._worker.start()
        self._entities = [
            session.declare_subscriber(key_expr, self._on_any),
            session.liveliness().declare_subscriber(f"{key_expr}{ADV_PUB}**", self._on_token, history=True),
        ]

    def _on_any(self, sample: zenoh.Sample) -> None:
        """The expression's plain subscriber: a plain publisher's sample passes; an AdvancedPublisher's is its key's
        subscriber's to hand on, and a first one from an unknown publisher asks for that subscriber."""
        info = sample.source_info
        if info is None:
            self._callback(sample)
            return
        source = source_id(info.source_id)
        key = str(sample.key_expr)
        if self._ledger.owner(source) is None:  # a sample ahead of its publisher's token
            self._want(key, source, f"{key}{ADV_PUB}{source[0]}/{source[1]}/**")
        for item in self._ledger.admit(WHOLE, source, int(info.source_sn), sample) or []:  # at its turn, or held
            self._callback(item)

    def _on_token(self, sample: zenoh.Sample) -> None:
        named = source_of_token(str(sample.key_expr))
        if sample.kind == zenoh.SampleKind.PUT and named is not None:
            self._want(named[0], named[1], str(sample.key_expr))  # the token's key is its cache queryable's

    def _want(self, key: str, source: Source, cache_key: str) -> None:
        """Give `source` to a subscriber of `key` declared for it, while nothing of it was handed on: at each
        appearance of its token too, since a link outage may have cut the history query of the one before. (A
        subscriber of its own, not the key's existing one declared anew: that one may still be in the middle of
        another publisher's history.)"""
        self._claim(Wanted(f"{key}#{next(self._serial)}", key, cache_key, source))

    def _claim(self, wanted: Wanted, only_if_empty: bool = True) -> None:
        if self._ledger.claim(wanted.source, wanted.owner, only_if_empty):
            with self._pending_lock:
                self._pending[wanted.owner] = wanted
            self._wanted.put(wanted)

    def _on_owned_sample(self, owner: str, sample: zenoh.Sample) -> None:
        info = sample.source_info
        if info is None:
            return
        source = source_id(info.source_id)
        items = self._ledger.admit(owner, source, int(info.source_sn), sample)
        if items is None:  # this subscriber lost the history: another one
            with self._pending_lock:
                lost = self._pending.get(owner)
            if lost is not None:
                log.info("subscriber of %s started after its history (attempt %d): another one", lost.key,
                         lost.attempt)
                self._claim(replace(lost, owner=f"{lost.key}#{next(self._serial)}", attempt=lost.attempt + 1),
                            only_if_empty=False)
            return
        missed = self._ledger.take_unreported(source)
        if missed:
            self._on_miss(SimpleNamespace(source=info.source_id, nb=missed))  # zenoh-ext's Miss, as ours
        for item in items:
            self._callback(item)

    def _on_owned_miss(self, owner: str, miss: Any) -> None:
        if self._ledger.owner(source_id(miss.source)) == owner:
            self._on_miss(miss)

    def _declare_wanted(self) -> None:
        """Declare each wanted subscriber, and undeclare those left owning no publisher, off zenoh's threads."""
        while (wanted := self._wanted.get()) is not None:
            reachable, newest = self._newest_cached(wanted.cache_key)
            if not reachable:
                log.warning("no cache of %s reachable after %.0f s: its history may be incomplete", wanted.key,
                            CACHE_WAIT_S)
            if wanted.attempt < ATTEMPTS:  # the last attempt takes its first sample as it comes
                self._ledger.cached(wanted.source, wanted.owner, newest)
            with self._lock:
                if self._closed:
                    return
                try:
                    sub = zext.declare_advanced_subscriber(
                        self._session, wanted.key, functools.partial(self._on_owned_sample, wanted.owner),
                        history=zext.HistoryConfig(),
                        recovery=zext.RecoveryConfig(periodic_queries=None, heartbeat=True) if self._recover else None,
                        subscriber_detection=True,
                    )
                    misses = sub.sample_miss_listener(functools.partial(self._on_owned_miss, wanted.owner))
                    self._owners[wanted.owner] = [sub, misses]
                except zenoh.ZError:  # a closing session
                    log.warning("subscriber of %s not declared", wanted.key, exc_info=True)
                owning = self._ledger.owners()
                for idle in self._owners.keys() - owning:
                    undeclare(self._owners.pop(idle))
            with self._pending_lock:
                for idle in self._pending.keys() - owning:
                    del self._pending[idle]

    def _newest_cached(self, cache_key: str) -> tuple[bool, int | None]:
        """Wait (up to CACHE_WAIT_S) until the cache on `cache_key` answers a query for its newest sample: (True, its
        sequence number), or (False, None) if it did not (or closed). A querier's matching status is not enough: it
        was true while a query found nothing."""
        deadline = time.monotonic() + CACHE_WAIT_S  # wall time paces a network wait, not data
        while not self._closed:
            try:
                # a cache replies on its publisher's key, not the queried one
                for reply in self._session.get(f"{cache_key}?_max=1", timeout=CACHE_PROBE_S,
                                               accept_replies=zenoh.ReplyKeyExpr.ANY):
                    if reply.ok is not None:
                        info = reply.ok.source_info
                        return True, None if info is None else int(info.source_sn)
            except zenoh.ZError:  # a closing session
                return False, None
            if time.monotonic() >= deadline:
                return False, None
            time.sleep(CACHE_POLL_S)
        return False, None

    def undeclare(self) -> None:
        with self._lock:
            self._closed = True
            self._wanted.put(None)
            undeclare(self._entities)
            for entities in self._owners.values():
                undeclare(entities)
            self._owners.clear()


def undeclare(entities: list[Any]) -> None:
    for entity in reversed(entities):
        try:
            entity.undeclare()
        except Exception:  # already gone with a closing session
            log.debug("undeclare failed", exc_info=True)

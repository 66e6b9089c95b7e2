"""A typed message bus over one Zenoh session: validated publish/subscribe of schema messages, and liveliness.

Entry: `Bus.open(config)`, `publish(key, msg)`, `subscribe(expr, cls, callback)`, `declare_alive`.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

import zenoh
import zenoh.ext as zext

from rssiloc.schemas import keys
from rssiloc.schemas.validation import MessageError, decode, encode
from rssiloc.services.runtime.bus.counters import Counters

T = TypeVar("T")
log = logging.getLogger(__name__)


def encoding_for(schema: type | str) -> zenoh.Encoding:
    """`application/json;<MessageName>` for a message class or a schema name."""
    return zenoh.Encoding.APPLICATION_JSON.with_schema(schema if isinstance(schema, str) else schema.__name__)


def schema_name(encoding: zenoh.Encoding | str) -> str | None:
    """The message name of an `application/json;<Name>` encoding, None for anything else."""
    text = str(encoding)
    prefix = "application/json;"
    return (text[len(prefix):] or None) if text.startswith(prefix) else None


def key_mismatch(key: str, msg: Any) -> str | None:
    """Why `msg` may not be published on `key` (an id of the key that the payload contradicts), or None. A key
    outside the registry names no ids, so nothing contradicts it."""
    try:
        _spec, ids = keys.parse(key)
    except ValueError:
        return None
    for name, value in ids.items():
        own = getattr(msg, name, None)
        if own is not None and str(own) != value:
            return f"payload {name} {own!r} is not the key's {value!r}"
    return None


class Bus:
    """One Zenoh session with typed helpers. Thread-safe for publishing; callbacks run on Zenoh threads."""

    def __init__(self, session: zenoh.Session, counters: Counters | None = None) -> None:
        self.session = session
        self.counters = counters if counters is not None else Counters(log)
        self._publishers: dict[str, Any] = {}
        self._put_locks: dict[str, threading.Lock] = {}  # key -> held around each put of its publisher
        self._lock = threading.Lock()
        self._declared: list[Any] = []
        self._cache: dict[str, int] = {}  # row name -> cache depth, where this bus overrides the registry
        self._queryables: dict[str, Any] = {}  # row name -> the queryable answering `get` on the row's pattern
        self._latest: dict[str, tuple[bytes, zenoh.Encoding, zenoh.Timestamp]] = {}  # key -> its last payload
        self._latest_lock = threading.Lock()
        self._keys_answered: dict[str, keys.KeySpec] = {}  # the keys of `on_get` rows published here

    @classmethod
    def open(cls, config: zenoh.Config, counters: Counters | None = None) -> Bus:
        return cls(zenoh.open(config), counters)

    # -- publishing ---------------------------------------------------------------------------------------------
    def set_cache(self, row: str, depth: int) -> None:
        """Keep `depth` samples per key of registry row `row` (instead of the registry's), for the publishers this
        bus declares from now on; ingest's `--cache` for rssi."""
        spec = keys.BY_NAME[row]
        if not spec.advanced or depth < 1:
            raise ValueError(f"{row}: only an advanced row has a cache, of >= 1 sample (not {depth})")
        self._cache[row] = depth

    def cache_depth(self, key: str) -> int:
        """Samples the publisher of `key` keeps: its registry row's depth (or this bus's override), 0 = plain."""
        spec = keys.spec_for(key)
        if spec is None or not spec.advanced:
            return 0
        return self._cache.get(spec.name, spec.cache)

    def declare_publisher(self, key: str, cls: type | str, cache: int | None = None) -> Any:
        """Declare (once) the publisher of `key`, as its registry row says (`cache_depth`); `cache` overrides the
        depth for this one key (tests that fill a cache; 0 = a plain publisher). With a depth, an AdvancedPublisher
        keeps the last `depth` samples for late joiners and gap recovery (heartbeat-based miss detection)."""
        with self._lock:
            pub = self._publishers.get(key)
            if pub is None:
                depth = self.cache_depth(key) if cache is None else cache
                if depth:
                    pub = zext.declare_advanced_publisher(
                        self.session, key, encoding=encoding_for(cls),
                        congestion_control=zenoh.CongestionControl.BLOCK,
                        cache=zext.CacheConfig(max_samples=depth),
                        # sporadic: a heartbeat only when the last sequence number changed; cheap on a thin radio link
                        sample_miss_detection=zext.MissDetectionConfig(heartbeat=None, sporadic_heartbeat=0.5),
                        publisher_detection=True,
                    )
                else:
                    pub = self.session.declare_publisher(
                        key, encoding=encoding_for(cls), congestion_control=zenoh.CongestionControl.BLOCK
                    )
                self._publishers[key] = pub
                self._put_locks[key] = threading.Lock()
                self._declare_queryable(key)
            return pub

    def wait_for_subscriber(self, key: str, timeout_s: float, stop: threading.Event) -> bool:
        """Wait up to `timeout_s` (s) until some subscriber on the bus matches `key`; False if none did (or `stop`).
        A put before the router has told this session of a subscriber reaches nobody: a one-shot publisher
        (calibrate, replay --max) waits here first. The AdvancedPublisher has no matching status, so a plain
        publisher on the same key probes."""
        probe = self.session.declare_publisher(key)
        try:
            deadline = time.monotonic() + max(0.0, timeout_s)
            while True:
                status = probe.matching_status  # a MatchingStatus at runtime (the stub says bool)
                if bool(getattr(status, "matching", status)):
                    return True
                left = deadline - time.monotonic()
                if left <= 0 or stop.wait(min(0.02, left)):
                    return False
        finally:
            probe.undeclare()

    def publish(self, key: str, msg: Any, cache: int | None = None) -> None:
        """Validate and publish `msg` on `key` (a MessageError for an invalid message, before anything is sent),
        delivered as the key's registry row says; `cache` as in `declare_publisher`."""
        payload = encode(msg)
        self._put(key, type(msg), payload, cache)

    def publish_raw(self, key: str, schema: str, payload: bytes, cache: int | None = None) -> None:
        """Publish an already-encoded payload (replay) with the encoding of message `schema`, delivered as `publish`
        delivers it."""
        self._put(key, schema, payload, cache)

    def _put(self, key: str, cls: type | str, payload: bytes, cache: int | None) -> None:
        pub = self.declare_publisher(key, cls, cache)
        # one put at a time per publisher: zenoh-ext numbers a sample when its put is built and caches and sends it
        # after, so two threads' puts could send N+1 before N is cached and a subscriber would count N as missed
        with self._put_locks[key]:
            pub.put(payload)
        if key in self._keys_answered:
            with self._latest_lock:
                self._latest[key] = (payload, pub.encoding, self.session.new_timestamp())

    # -- answering plain `get` ----------------------------------------------------------------------------------
    def _declare_queryable(self, key: str) -> None:
        """One queryable per `on_get` row, on the row's pattern, declared with the row's first publisher (under
        self._lock); it answers for every key of the row this bus published."""
        spec = keys.spec_for(key)
        if spec is None or not spec.on_get:
            return
        self._keys_answered[key] = spec
        if spec.name not in self._queryables:
            self._queryables[spec.name] = queryable = self.session.declare_queryable(spec.pattern, self._on_query)
            self._declared.append(queryable)

    def _on_query(self, query: zenoh.Query) -> None:
        asked = query.key_expr
        with self._latest_lock:
            latest = list(self._latest.items())
        for key, (payload, encoding, stamp) in latest:
            try:
                if asked.intersects(zenoh.KeyExpr(key)):
                    query.reply(key, payload, encoding=encoding, timestamp=stamp)
            except Exception:  # a querier gone mid-reply; one failed reply must not kill Zenoh's thread
                log.debug("reply on %s failed", key, exc_info=True)

    # -- subscribing --------------------------------------------------------------------------------------------
    def _decoder(self, cls: type[T], callback: Callable[[str, T], None]) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            try:
                msg = decode(cls, sample.payload.to_bytes())
                mismatch = key_mismatch(key, msg)
            except MessageError as exc:
                self.counters.reject("bad_message", f"{key}: {exc}")
                return
            except Exception as exc:  # a decoder bug is one rejected message, never a dead callback thread
                self.counters.reject("bad_message", f"{key}: {type(exc).__name__}: {exc}")
                return
            if mismatch:
                self.counters.reject("key_mismatch", f"{key}: {mismatch}")
                return
            try:
                callback(key, msg)
            except Exception:  # a bug in a handler must not kill Zenoh's thread silently
                self.counters.add("handler_errors")
                log.exception("handler failed for %s", key)

        return on_sample

    def subscribe(self, key_expr: str, cls: type[T], callback: Callable[[str, T], None],
                  history: bool | None = None) -> Any:
        """Subscribe to `key_expr`, decoding each payload as `cls`, with the delivery of the expression's registry row
        (`keys.spec_for`: the row of a key, or the one row whose pattern includes a wildcard expression): with the
        row's history, an AdvancedSubscriber also fetches what AdvancedPublishers cached (late join); with its
        recovery, it recovers missed samples. `history` True/False overrides the row: both history and recovery, or
        neither (a plain subscriber)."""
        return self.subscribe_raw(key_expr, self._decoder(cls, callback), history)

    def subscribe_raw(self, key_expr: str, callback: Callable[[zenoh.Sample], None],
                      history: bool | None = None) -> Any:
        """Undecoded samples of `key_expr` (the recorder); `history` as in `subscribe`."""
        spec = keys.spec_for(key_expr)
        if history is None:
            late = spec is not None and spec.advanced and spec.history
            recover = spec is not None and spec.advanced and spec.recovered
        else:
            late = recover = history
        sub: Any
        if late or recover:
            sub = zext.declare_advanced_subscriber(
                self.session, key_expr, callback,
                history=zext.HistoryConfig(detect_late_publishers=True) if late else None,
                recovery=zext.RecoveryConfig(periodic_queries=None, heartbeat=True) if recover else None,
                subscriber_detection=True,
            )
            self._declared.append(sub)
            row = spec.name if spec else "other"
            self._declared.append(sub.sample_miss_listener(self._miss_counter(row)))
            for name in ("missed_samples", f"missed_samples_{row}"):
                self.counters.add(name, 0)  # in the status from the start: 0 is news too
        else:
            sub = self.session.declare_subscriber(key_expr, callback)
            self._declared.append(sub)
        return sub

    def _miss_counter(self, row: str) -> Callable[[Any], None]:
        """A sample-miss listener: samples an AdvancedSubscriber saw missing and could not recover (from a
        publisher's cache too shallow for the gap, or none), counted in total and per registry row."""
        def on_miss(miss: Any) -> None:
            try:
                n = int(miss.nb)
                self.counters.add("missed_samples", n)
                self.counters.add(f"missed_samples_{row}", n)
                log.warning("missed %d %s sample(s) from publisher %s", n, row, miss.source)
            except Exception:  # never raise into Zenoh's thread
                log.debug("miss listener failed", exc_info=True)

        return on_miss

    # -- liveliness ---------------------------------------------------------------------------------------------
    def declare_alive(self, service: str, instance: str) -> Any:
        """Declare `rssiloc/alive/{service}/{instance}`: the service is ready."""
        token = self.session.liveliness().declare_token(keys.alive(service, instance))
        self._declared.append(token)
        return token

    def close(self) -> None:
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except Exception:  # already gone with a closing session; nothing to lose here
                log.debug("undeclare failed", exc_info=True)
        self._declared.clear()
        self.session.close()

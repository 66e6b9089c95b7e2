"""A typed message bus over one Zenoh session: validated publish/subscribe of schema messages, and liveliness.

Payloads are JSON with encoding `application/json;<MessageName>`, which the recorder turns into the MCAP schema.
Subscribers decode and validate every payload; one that fails is counted (`rejected_bad_message`) and logged by the
service's Counters, never raised into Zenoh's callback thread. Identity is the key: a message whose ids (vehicle,
channel, site, service) disagree with the key it arrived on is rejected (`rejected_key_mismatch`), so a publisher
allowed only under its own keys cannot speak for another vehicle.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any, TypeVar

import zenoh
import zenoh.ext as zext
from rssiloc.schemas import keys
from rssiloc.schemas.validation import MessageError, decode, encode
from rssiloc.services.runtime.counters import Counters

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
        self._lock = threading.Lock()
        self._declared: list[Any] = []

    @classmethod
    def open(cls, config: zenoh.Config, counters: Counters | None = None) -> Bus:
        return cls(zenoh.open(config), counters)

    # -- publishing ---------------------------------------------------------------------------------------------
    def declare_publisher(self, key: str, cls: type | str, cache: int | None = None) -> Any:
        """Declare (once) the publisher of `key`. With `cache`, an AdvancedPublisher keeps the last `cache`
        samples for late joiners and gap recovery (heartbeat-based miss detection)."""
        with self._lock:
            pub = self._publishers.get(key)
            if pub is None:
                if cache:
                    pub = zext.declare_advanced_publisher(
                        self.session, key, encoding=encoding_for(cls),
                        congestion_control=zenoh.CongestionControl.BLOCK,
                        cache=zext.CacheConfig(max_samples=cache),
                        # sporadic: a heartbeat only when the last sequence number changed; cheap on a thin radio link
                        sample_miss_detection=zext.MissDetectionConfig(heartbeat=None, sporadic_heartbeat=0.5),
                        publisher_detection=True,
                    )
                else:
                    pub = self.session.declare_publisher(
                        key, encoding=encoding_for(cls), congestion_control=zenoh.CongestionControl.BLOCK
                    )
                self._publishers[key] = pub
            return pub

    def publish(self, key: str, msg: Any, cache: int | None = None, check: bool = True) -> None:
        """Validate and publish `msg` on `key` (a MessageError for an invalid message, before anything is sent);
        `check=False` only for values already validated more strictly by the caller (see `encode`)."""
        payload = encode(msg, check)
        self.declare_publisher(key, type(msg), cache).put(payload)

    def publish_raw(self, key: str, schema: str, payload: bytes, cache: int | None = None) -> None:
        """Publish an already-encoded payload (replay) with the encoding of message `schema`."""
        self.declare_publisher(key, schema, cache).put(payload)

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
                  history: bool = False) -> Any:
        """Subscribe to `key_expr`, decoding each payload as `cls`. With `history`, an AdvancedSubscriber also
        fetches what AdvancedPublishers cached (late join) and recovers missed samples."""
        return self.subscribe_raw(key_expr, self._decoder(cls, callback), history)

    def subscribe_raw(self, key_expr: str, callback: Callable[[zenoh.Sample], None], history: bool = False) -> Any:
        """Undecoded samples of `key_expr` (the recorder); `history` as in `subscribe`."""
        sub: Any
        if history:
            sub = zext.declare_advanced_subscriber(
                self.session, key_expr, callback,
                history=zext.HistoryConfig(detect_late_publishers=True),
                recovery=zext.RecoveryConfig(periodic_queries=None, heartbeat=True),
                subscriber_detection=True,
            )
        else:
            sub = self.session.declare_subscriber(key_expr, callback)
        self._declared.append(sub)
        return sub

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

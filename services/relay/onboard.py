"""The onboard end of the relay: the vehicle's samples, calibrations and truth -> numbered batches -> the store and
the live key; the store's history answered to the ground, at a bounded query rate."""

from __future__ import annotations

import argparse
import threading
import time
from typing import Any

import zenoh

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Calibration, RssiSample, SimTruth
from rssiloc.schemas.validation import encode
from rssiloc.services.relay.codec import Extra, RadioError, decode_batch, encode_batch
from rssiloc.services.relay.store import BatchStore, store_counters
from rssiloc.services.runtime.bus.zenoh_bus import Bus

BATCH_HOLD_S = 0.2  # a scan's samples arrive within milliseconds of each other: a batch goes this long after its first
MAX_BATCH_SAMPLES = 256  # a recovery burst goes out in batches of at most this many samples (~2 kB)
MAX_REPLY_BYTES = 256 * 1024  # one history reply at most (a 57.6 kbit/s radio: ~45 s of it)
QUERY_RATE_HZ, QUERY_BURST = 10.0, 20  # history queries answered a second (the GCS paces itself to ~1/s)


class Onboard:
    """Samples -> batches -> store + live; the history queryable."""

    def __init__(self, bus: Bus, args: argparse.Namespace) -> None:
        self.bus, self.vehicle = bus, args.vehicle
        self.store = BatchStore(args.store, int(args.store_max_mb * 1e6))
        self.lock = threading.Lock()
        self.pending: list[RssiSample] = []
        self.extras: list[Extra] = []
        self.first_arrival = 0.0  # monotonic time the oldest pending sample or extra arrived
        self.seen: set[tuple[int, int]] = set()  # (channel, t_ns) of every stored sample
        self.seen_extras: set[bytes] = set()
        for seq in self.store.seqs():
            payload = self.store.get(seq)
            if payload is None:
                continue
            try:
                batch = decode_batch(self.vehicle, payload)
            except RadioError:
                bus.counters.reject("store_unreadable", f"stored batch {seq}")
                continue
            self.seen.update((s.channel, s.t_ns) for s in batch.samples)
            self.seen_extras.update(e.payload for e in batch.extras)
        bus.counters.add("stored_batches", len(self.store))
        self.seq = self.store.next_seq  # numbering is the relay's: a batch the disk could not keep still has its seq
        self.queries = TokenBucket(QUERY_RATE_HZ, QUERY_BURST)
        self.live = bus.session.declare_publisher(keys.radio_live(self.vehicle), priority=zenoh.Priority.DATA_HIGH,
                                                  congestion_control=zenoh.CongestionControl.DROP)

    def start(self) -> None:
        v = self.vehicle
        self.bus.subscribe(keys.rssi_all(v), RssiSample, self.on_sample)
        self.bus.subscribe(keys.calibration_all(v), Calibration, self.on_extra)
        self.bus.subscribe(keys.truth(v), SimTruth, self.on_extra)
        self.queryable = self.bus.session.declare_queryable(keys.radio_history(v), self.on_query)

    def on_sample(self, _key: str, s: RssiSample) -> None:
        with self.lock:
            if (s.channel, s.t_ns) in self.seen:
                self.bus.counters.add("duplicates")
                return
            self.seen.add((s.channel, s.t_ns))
            if not (self.pending or self.extras):
                self.first_arrival = time.monotonic()
            self.pending.append(s)

    def on_extra(self, key: str, msg: Any) -> None:
        payload = encode(msg)
        with self.lock:
            if payload in self.seen_extras:
                return
            self.seen_extras.add(payload)
            self.extras.append(Extra(key, type(msg).__name__, payload))
            self.first_arrival = 0.0  # a calibration goes out at once

    def tick(self) -> None:
        """Send what is due: a scan whose samples stopped arriving, or a full batch."""
        with self.lock:
            due = (self.pending or self.extras) and (
                time.monotonic() - self.first_arrival >= BATCH_HOLD_S or len(self.pending) >= MAX_BATCH_SAMPLES)
            if not due:
                return
            samples, self.pending = self.pending[:MAX_BATCH_SAMPLES], self.pending[MAX_BATCH_SAMPLES:]
            extras, self.extras = self.extras, []
            self.first_arrival = time.monotonic()  # what is left over (a burst) goes in the next tick's batch
        seq, self.seq = self.seq, self.seq + 1
        payload = encode_batch(seq, samples, extras)
        if not self.store.append(seq, payload):  # a full or failing disk: counted; the batch still goes out live
            self.bus.counters.add("batches_not_stored")
        self.bus.counters.add("batches")
        self.bus.counters.add("samples", len(samples))
        self.bus.counters.add("radio_bytes", len(payload))
        self.live.put(payload)

    def on_query(self, query: zenoh.Query) -> None:
        try:
            params = query.parameters
            first = int(params.get("from") or 0)
            last = int(params.get("to") or self.store.next_seq - 1)
            budget = min(int(params.get("max_bytes") or 16384), MAX_REPLY_BYTES)  # a radio's worth, never 256 MB
            if min(first, last, budget) < 0:
                raise ValueError("negative")
        except (TypeError, ValueError):
            self.bus.counters.reject("bad_query", f"history query {query.selector}")
            query.reply_err(b"bad parameters: from, to, max_bytes are integers >= 0")
            return
        if not self.queries.take(time.monotonic()):
            self.bus.counters.reject("query_rate", f"history query {query.selector}: over {QUERY_RATE_HZ:g}/s")
            query.reply_err(b"too many history queries: ask again later")
            query.drop()
            return
        try:
            n = 0
            for _seq, payload in self.store.range(first, last, budget):
                query.reply(keys.radio_history(self.vehicle), payload, priority=zenoh.Priority.BACKGROUND)
                n += 1
            self.bus.counters.add("history_batches_sent", n)
        finally:
            query.drop()

    def status_counters(self) -> dict[str, int]:
        return {"next_seq": self.seq, "store_batches": len(self.store), **store_counters(self.store)}


class TokenBucket:
    """At most rate_hz events a second on average, bursts of `burst` (wall time: queries arrive in wall time)."""

    def __init__(self, rate_hz: float, burst: int) -> None:
        self.rate_hz, self.burst = rate_hz, float(burst)
        self.tokens: float = float(burst)
        self.at: float | None = None

    def take(self, now: float) -> bool:
        if self.at is not None:
            self.tokens = min(self.burst, self.tokens + (now - self.at) * self.rate_hz)
        self.at = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True

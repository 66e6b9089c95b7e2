"""`rssiloc relay`: one copy of every sample over the radio, kept onboard until the ground has it.

`--role onboard` (on the aircraft, beside ingest): subscribes the vehicle's samples (with history and recovery from
ingest's cache, so a relay restart loses nothing ingest still holds), calibrations and truth; writes each scan as
one compact batch (relay/codec.py, ~7 bytes a sample) into a persistent bounded store (`--store DIR`,
relay/store.py) and publishes it on `rssiloc/{vehicle}/radio/live` at high priority; answers
`rssiloc/{vehicle}/radio/history?from=A;to=B;max_bytes=N` from the store at background priority.

`--role gcs` (on the ground): receives the live batches, keeps its own store, and republishes every sample,
calibration and truth on its original key with the registry's delivery (the AdvancedPublisher cache there serves
every GCS consumer locally: estimator, recorder, view, a restarted anything), each exactly once. Gaps (an outage,
a GCS restart, a late start) are fetched from the onboard store in chunks of `--chunk-s` of `--history-share` of
`--link-bps` (relay/catchup.py): any outage catches up, live batches first. A restarted GCS relay republishes its
own store from disk and fetches only what it never had.

Deploy with the relay's router configs (deploy/relay/), whose access control keeps the raw sample keys off the
radio, so only the relay's copy crosses.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import zenoh

from rssiloc import __version__
from rssiloc.schemas import keys
from rssiloc.schemas.messages import Calibration, RssiSample, ServiceStatus, SimTruth
from rssiloc.schemas.validation import MessageError, encode
from rssiloc.services.relay import catchup
from rssiloc.services.relay.codec import Extra, RadioError, check_extra, decode_batch, encode_batch
from rssiloc.services.relay.store import BatchStore
from rssiloc.services.runtime.arg_types import positive
from rssiloc.services.runtime.bus import Bus
from rssiloc.services.runtime.service import Ready, add_common_args, service_main

BATCH_HOLD_S = 0.2  # a scan's samples arrive within milliseconds of each other: a batch goes this long after its first
MAX_BATCH_SAMPLES = 256  # a recovery burst goes out in batches of at most this many samples (~2 kB)
STALE_HEAD_S = 5.0  # the GCS asks the onboard store for its newest seq at least this often
MAX_REPLY_BYTES = 256 * 1024  # one history reply at most (a 57.6 kbit/s radio: ~45 s of it)
QUERY_RATE_HZ, QUERY_BURST = 10.0, 20  # history queries answered a second (the GCS paces itself to ~1/s)
MAX_SEQ_AHEAD = 86_400  # a batch numbered further beyond the newest known than a day of 1 s batches is forged


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rssiloc relay", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--role", choices=("onboard", "gcs"), required=True, help="which end of the radio")
    parser.add_argument("--vehicle", required=True, help="vehicle id (as ingest names it: v{system id})")
    parser.add_argument("--store", type=Path, required=True, metavar="DIR", help="the persistent batch store")
    parser.add_argument("--store-max-mb", type=positive(1e6), default=256.0, help="bound of the store (default 256 MB)")
    parser.add_argument("--link-bps", type=positive(1e9), default=57600.0, help="the radio's rate, bit/s (gcs)")
    parser.add_argument("--history-share", type=positive(1.0), default=0.8,
                        help="share of --link-bps the catch-up may use on average (gcs; default 0.8)")
    parser.add_argument("--chunk-s", type=positive(60.0), default=1.0,
                        help="one history chunk is this many seconds of the catch-up's share of the link; the live "
                             "data it delays waits at most about that long (gcs; default 1)")
    parser.add_argument("--chunk-timeout-s", type=positive(600.0), default=8.0,
                        help="one history chunk's timeout (gcs)")
    parser.add_argument("--status-period-s", type=positive(3600.0), default=1.0, help="status period (s)")
    add_common_args(parser)
    return parser


def check(args: argparse.Namespace) -> None:
    keys.radio_live(args.vehicle)  # ValueError for a bad id
    if not 0 < args.history_share <= 1:
        raise ValueError(f"--history-share {args.history_share}: must be in (0, 1]")
    if args.store.exists() and not args.store.is_dir():
        raise ValueError(f"--store {args.store} is not a directory")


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


class Ground:
    """Live batches and fetched history -> store + local republication, once each."""

    def __init__(self, bus: Bus, args: argparse.Namespace, stop: threading.Event) -> None:
        self.bus, self.vehicle, self.stop = bus, args.vehicle, stop
        self.store = BatchStore(args.store, int(args.store_max_mb * 1e6))
        self.lock = threading.Lock()
        self.newest = self.store.next_seq - 1
        self.pacer = catchup.Pacer(args.link_bps, args.history_share, args.chunk_s)
        self.chunk_timeout_s = args.chunk_timeout_s
        self.head_asked = 0.0

    def start(self) -> None:
        for seq in self.store.seqs():  # a restarted relay serves its consumers from disk, not over the radio
            payload = self.store.get(seq)
            if payload is not None:
                self._republish(payload, "restored")
        self.bus.session.declare_subscriber(keys.radio_live(self.vehicle), self.on_live)
        threading.Thread(target=self.catch_up, name="catch-up", daemon=True).start()

    def on_live(self, sample: zenoh.Sample) -> None:
        self.accept(sample.payload.to_bytes(), "live")

    def accept(self, payload: bytes, how: str) -> None:
        try:
            seq = self._republish(payload, how, check_new=True)
        except RadioError as exc:
            self.bus.counters.reject("bad_batch", str(exc))
            return
        if seq is not None:
            with self.lock:
                self.newest = max(self.newest, seq)

    def _republish(self, payload: bytes, how: str, check_new: bool = False) -> int | None:
        batch = decode_batch(self.vehicle, payload)
        if check_new:
            with self.lock:
                if self.newest >= 0 and batch.seq > self.newest + MAX_SEQ_AHEAD:  # more than the aircraft made
                    self.bus.counters.reject("seq_ahead", f"batch {batch.seq}: the newest is {self.newest}")
                    return None
                if batch.seq in self.store:
                    self.bus.counters.add("duplicate_batches")
                    return batch.seq
                self.store.append(batch.seq, payload)
        for s in batch.samples:
            self.bus.publish(keys.rssi(s.vehicle, s.channel), s)
        for e in batch.extras:
            try:
                spec, ids = keys.parse(e.key)
                if ids.get("vehicle") != self.vehicle or spec.message is None or spec.message.__name__ != e.schema:
                    raise MessageError(f"{e.key} is not a {e.schema} key of {self.vehicle}")
                check_extra(e)
            except (ValueError, MessageError) as exc:
                self.bus.counters.reject("bad_extra", str(exc))
                continue
            self.bus.publish_raw(e.key, e.schema, e.payload)
        self.bus.counters.add(f"batches_{how}")
        self.bus.counters.add(f"samples_{how}", len(batch.samples))
        return batch.seq

    def catch_up(self) -> None:
        """Fetch the gaps oldest first, one paced chunk at a time."""
        selector = keys.radio_history(self.vehicle)
        while not self.stop.is_set():
            with self.lock:
                newest = self.newest
            chunk = catchup.next_chunk(catchup.gaps(self.store.seqs(), newest), self.pacer.chunk_batches())
            if chunk is None:
                if time.monotonic() - self.head_asked >= STALE_HEAD_S:
                    self._ask_head(selector)
                if self.head_asked:
                    self.stop.wait(0.5)
                continue
            began, nbytes, nbatches = time.monotonic(), 0, 0
            try:
                replies = self.bus.session.get(
                    f"{selector}?from={chunk[0]};to={chunk[1]};max_bytes={self.pacer.chunk_bytes}",
                    timeout=self.chunk_timeout_s, priority=zenoh.Priority.BACKGROUND,
                    consolidation=zenoh.ConsolidationMode.NONE)  # every reply has the same key: keep them all
                for reply in replies:
                    if reply.ok is None:
                        continue
                    payload = reply.ok.payload.to_bytes()
                    nbytes += len(payload)
                    nbatches += 1
                    self.accept(payload, "history")
            except Exception as exc:  # a query that fails is retried, never fatal
                self.bus.counters.reject("history_query_failed", f"{type(exc).__name__}: {exc}")
            self.pacer.note(nbytes, nbatches)
            self.bus.counters.add("history_chunks")
            if nbatches == 0:  # the aircraft is out of reach: ask again a little later
                self.stop.wait(1.0)
                continue
            self.stop.wait(self.pacer.wait_after(nbytes, time.monotonic() - began))

    def _ask_head(self, selector: str) -> None:
        """What the onboard store has beyond the newest seq known here (the tail an outage hid when no live batch
        followed it): asked every STALE_HEAD_S, at once again while it brings something."""
        with self.lock:
            newest = self.newest
        got = 0
        try:
            for reply in self.bus.session.get(f"{selector}?from={newest + 1};max_bytes={self.pacer.chunk_bytes}",
                                              timeout=self.chunk_timeout_s, priority=zenoh.Priority.BACKGROUND,
                                              consolidation=zenoh.ConsolidationMode.NONE):
                if reply.ok is not None:
                    self.accept(reply.ok.payload.to_bytes(), "history")
                    got += 1
        except Exception as exc:
            self.bus.counters.reject("history_query_failed", f"{type(exc).__name__}: {exc}")
        self.head_asked = 0.0 if got else time.monotonic()

    def status_counters(self) -> dict[str, int]:
        with self.lock:
            newest = self.newest
        missing = sum(b - a + 1 for a, b in catchup.gaps(self.store.seqs(), newest))
        return {"next_seq": newest + 1, "store_batches": len(self.store), "missing_batches": missing,
                **store_counters(self.store)}


def store_counters(store: BatchStore) -> dict[str, int]:
    return {"store_dropped_bound": store.dropped_bound, "store_dropped_torn": store.dropped_torn,
            "store_dropped_corrupt": store.dropped_corrupt, "store_dropped_disk_full": store.dropped_disk_full,
            "store_write_errors": store.write_errors}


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


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    role: Onboard | Ground = Onboard(bus, args) if args.role == "onboard" else Ground(bus, args, stop)
    role.start()
    ready()
    instance = args.instance or f"relay-{args.role}"
    status_key = keys.status(args.vehicle, f"relay-{args.role}")
    last_status = 0.0
    try:
        while not stop.is_set():
            if isinstance(role, Onboard):
                role.tick()
            now = time.monotonic()
            if now - last_status >= args.status_period_s:
                counters = {**bus.counters.snapshot(), **role.status_counters()}
                bus.publish(status_key, ServiceStatus(0, args.vehicle, f"relay-{args.role}", instance, counters,
                                                      __version__))
                last_status = now
            stop.wait(0.02)
        if isinstance(role, Onboard):
            role.first_arrival = 0.0
            role.tick()
    finally:
        role.store.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("relay", build_parser(), run, argv, check)


if __name__ == "__main__":
    sys.exit(main())

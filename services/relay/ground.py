"""The ground end of the relay: live batches and the history fetched from the onboard store -> its own store and
every sample, calibration and truth republished on its original key, once each."""

from __future__ import annotations

import argparse
import threading
import time

import zenoh

from rssiloc.schemas import keys
from rssiloc.schemas.validation import MessageError
from rssiloc.services.relay import catchup
from rssiloc.services.relay.codec import RadioError, check_extra, decode_batch
from rssiloc.services.relay.store import BatchStore, store_counters
from rssiloc.services.runtime.bus.zenoh_bus import Bus

STALE_HEAD_S = 5.0  # the GCS asks the onboard store for its newest seq at least this often
MAX_SEQ_AHEAD = 86_400  # a batch numbered further beyond the newest known than a day of 1 s batches is forged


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

"""A bounded, persistent store of radio batches by sequence number: the onboard source of truth, and the GCS's copy.

Entry: `BatchStore.append(seq, payload)`, `get(seq)`, `range(first, last, max_bytes)`, `next_seq()`.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import contextlib
import errno
import os
import struct
import threading
import time
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

HEADER = struct.Struct("<IIQ")
SEGMENT_BYTES = 4 * 1024 * 1024
MAX_RECORD = 1 << 20


class BatchStore:
    """Batches by seq (ints >= 0, any order, each once): append, get, ranges; thread-safe."""

    def __init__(self, directory: str | Path, max_bytes: int = 256 * 1024 * 1024, sync_s: float = 1.0) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.max_bytes, self.sync_s = max_bytes, sync_s
        self._lock = threading.Lock()
        self._index: dict[int, tuple[Path, int, int]] = {}  # seq -> (segment, payload offset, length)
        self._segments: list[tuple[Path, int]] = []  # (path, bytes), oldest first
        self.dropped_torn = 0  # torn tails cut at open
        self.dropped_corrupt = 0  # corrupt stretches skipped at open (the reader resynced after each)
        self.dropped_bound = 0  # batches deleted to stay under max_bytes
        self.dropped_disk_full = 0  # batches deleted to make room on a full disk
        self.write_errors = 0  # batches that could not be written (live data went on without them)
        for path in sorted(self.dir.glob("seg-*.bin")):
            self._load(path)
        self._out: BinaryIO | None = None
        self._last_sync = time.monotonic()

    # -- reading the directory ---------------------------------------------------------------------------------
    def _load(self, path: Path) -> None:
        data = path.read_bytes()
        i = good = 0
        while i + HEADER.size <= len(data):
            end = _record_end(data, i)
            if end is None:  # not a record here: resync at the next offset where one starts
                nxt = _next_record(data, i + 1)
                if nxt is None:
                    break
                self.dropped_corrupt += 1
                i = nxt
                continue
            _length, _crc, seq = HEADER.unpack_from(data, i)
            self._index[seq] = (path, i + HEADER.size, end - i - HEADER.size)
            i = good = end
        if good < len(data):  # a torn tail after the last whole record: cut it
            self.dropped_torn += 1
            with contextlib.suppress(OSError), path.open("r+b") as f:  # a failing disk: the tail stays, skipped
                f.truncate(good)
        self._segments.append((path, good))

    # -- writing -----------------------------------------------------------------------------------------------
    @property
    def next_seq(self) -> int:
        with self._lock:
            return max(self._index, default=-1) + 1

    def __contains__(self, seq: int) -> bool:
        with self._lock:
            return seq in self._index

    def __len__(self) -> int:
        with self._lock:
            return len(self._index)

    def append(self, seq: int, payload: bytes) -> bool:
        """Store batch `seq` (False if it is already there, or if it could not be written: counted)."""
        if len(payload) > MAX_RECORD:
            raise ValueError(f"batch of {len(payload)} bytes, more than {MAX_RECORD}")
        with self._lock:
            if seq in self._index:
                return False
            for attempt in range(2):
                try:
                    return self._write(seq, payload)
                except OSError as exc:
                    self._reopen_after_error()
                    if attempt == 0 and exc.errno in (errno.ENOSPC, errno.EDQUOT) and self._drop_oldest():
                        continue
                    self.write_errors += 1
                    return False
            return False

    def _drop_oldest(self) -> bool:
        """Delete the oldest closed segment to make room (False when there is none but the one being written)."""
        if len(self._segments) < 2:
            return False
        self.dropped_disk_full += self._delete_oldest_segment()
        return True

    def _delete_oldest_segment(self) -> int:
        """Delete the oldest segment and its batches from the index; how many batches went."""
        path, _size = self._segments.pop(0)
        gone = [s for s, (p, _o, _n) in self._index.items() if p == path]
        for s in gone:
            del self._index[s]
        path.unlink(missing_ok=True)
        return len(gone)

    def _reopen_after_error(self) -> None:
        """After a failed write the segment may end in a partial record: the next write starts a new segment (the
        partial one is skipped at the next open by the resync)."""
        if self._out is not None:
            with contextlib.suppress(OSError):
                self._out.close()
            self._out = None

    def _write(self, seq: int, payload: bytes) -> bool:
        if self._out is None or self._segments[-1][1] >= SEGMENT_BYTES:
            self._roll(seq)
        assert self._out is not None
        path, size = self._segments[-1]
        record = HEADER.pack(len(payload), zlib.crc32(payload), seq) + payload
        self._out.write(record)
        self._out.flush()
        self._index[seq] = (path, size + HEADER.size, len(payload))
        self._segments[-1] = (path, size + len(record))
        if time.monotonic() - self._last_sync >= self.sync_s:
            os.fsync(self._out.fileno())
            self._last_sync = time.monotonic()
        self._bound()
        return True

    def _roll(self, seq: int) -> None:
        if self._out is not None:
            self._out.close()
            self._out = None
        path = self.dir / f"seg-{seq:016d}-{len(self._segments):06d}.bin"
        while any(p == path for p, _s in self._segments):  # a new segment after a failed write: a fresh name
            path = path.with_name(path.stem + "x.bin")
        self._out = path.open("ab")
        self._segments.append((path, path.stat().st_size))

    def _bound(self) -> None:
        while sum(size for _p, size in self._segments) > self.max_bytes and len(self._segments) > 1:
            self.dropped_bound += self._delete_oldest_segment()

    def __enter__(self) -> BatchStore:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        with self._lock:
            if self._out is not None:
                self._out.flush()
                os.fsync(self._out.fileno())
                self._out.close()
                self._out = None

    # -- reading -----------------------------------------------------------------------------------------------
    def get(self, seq: int) -> bytes | None:
        with self._lock:
            where = self._index.get(seq)
            if where is None:
                return None
            if self._out is not None:
                self._out.flush()
        path, offset, length = where
        with path.open("rb") as f:
            f.seek(offset)
            return f.read(length)

    def seqs(self) -> list[int]:
        with self._lock:
            return sorted(self._index)

    def range(self, first: int, last: int, max_bytes: int) -> Iterator[tuple[int, bytes]]:
        """Batches first..last (inclusive) that the store has, in order, until `max_bytes` of payload (at least one)."""
        with self._lock:
            wanted = sorted(s for s in self._index if first <= s <= last)
        total = 0
        for seq in wanted:
            payload = self.get(seq)
            if payload is None:
                continue
            if total and total + len(payload) > max_bytes:
                return
            total += len(payload)
            yield seq, payload


def _record_end(data: bytes, i: int) -> int | None:
    """The end offset of a whole, CRC-valid record starting at i, else None."""
    if i + HEADER.size > len(data):
        return None
    length, crc, _seq = HEADER.unpack_from(data, i)
    end = i + HEADER.size + length
    if length > MAX_RECORD or end > len(data) or zlib.crc32(data[i + HEADER.size:end]) != crc:
        return None
    return end


def _next_record(data: bytes, start: int) -> int | None:
    """The first offset >= start where a valid record begins (the resync after a corrupt stretch), else None."""
    for i in range(start, len(data) - HEADER.size + 1):
        if _record_end(data, i) is not None:
            return i
    return None


def store_counters(store: BatchStore) -> dict[str, int]:
    """What the store dropped or failed to write, as status counters (each end's status has them)."""
    return {"store_dropped_bound": store.dropped_bound, "store_dropped_torn": store.dropped_torn,
            "store_dropped_corrupt": store.dropped_corrupt, "store_dropped_disk_full": store.dropped_disk_full,
            "store_write_errors": store.write_errors}

"""The relay's persistent batch store and catch-up bookkeeping (services/relay/store.py, catchup.py): whatever was
completely written survives a restart, a torn tail is cut, the bound is the only loss, and gaps are fetched oldest
first in paced chunks."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rssiloc.services.relay import catchup
from rssiloc.services.relay.store import HEADER, BatchStore


def test_batches_survive_a_restart_and_numbering_goes_on(tmp_path: Path) -> None:
    store = BatchStore(tmp_path)
    for seq in range(5):
        assert store.append(seq, f"batch {seq}".encode())
    assert not store.append(3, b"again")  # each seq once
    store.close()
    with BatchStore(tmp_path) as again:
        assert again.next_seq == 5 and again.seqs() == [0, 1, 2, 3, 4] and again.get(3) == b"batch 3"
        assert [s for s, _p in again.range(1, 3, 10_000)] == [1, 2, 3]


def test_a_torn_tail_is_cut_and_everything_before_it_kept(tmp_path: Path) -> None:
    store = BatchStore(tmp_path)
    for seq in range(3):
        store.append(seq, b"x" * 40)
    store.close()
    segment = next(tmp_path.glob("seg-*.bin"))
    data = segment.read_bytes()
    segment.write_bytes(data + HEADER.pack(40, 0, 3) + b"y" * 10)  # a crash mid-record
    with BatchStore(tmp_path) as again:
        assert again.seqs() == [0, 1, 2] and again.dropped_torn == 1 and segment.stat().st_size == len(data)
        assert again.append(3, b"z")  # and writing goes on after the cut
    with BatchStore(tmp_path) as third:
        assert third.get(3) == b"z"


def test_a_corrupted_record_is_skipped_and_the_reader_resyncs(tmp_path: Path) -> None:
    """Issue 24 item 6: a flipped bit lost the rest of the segment (the record was taken for a torn tail)."""
    store = BatchStore(tmp_path)
    for seq in range(3):
        store.append(seq, bytes([seq]) * 20)
    store.close()
    segment = next(tmp_path.glob("seg-*.bin"))
    data = bytearray(segment.read_bytes())
    data[HEADER.size + 20 + HEADER.size + 5] ^= 0xFF  # inside batch 1's payload: its CRC fails
    segment.write_bytes(bytes(data))
    with BatchStore(tmp_path) as again:
        assert again.seqs() == [0, 2] and again.dropped_corrupt == 1 and again.dropped_torn == 0
        assert again.get(2) == bytes([2]) * 20
    assert segment.stat().st_size == len(data)  # nothing cut: the intact batch after it stays on disk


def test_one_flipped_bit_in_a_thousand_batches_loses_one(tmp_path: Path) -> None:
    with BatchStore(tmp_path) as store:
        for seq in range(1000):
            store.append(seq, seq.to_bytes(4, "little") * 10)
    segment = next(tmp_path.glob("seg-*.bin"))
    data = bytearray(segment.read_bytes())
    data[len(data) // 100] ^= 0x01  # 1% into the segment
    segment.write_bytes(bytes(data))
    with BatchStore(tmp_path) as again:
        assert len(again) == 999 and again.dropped_corrupt == 1 and again.next_seq == 1000


def test_a_full_disk_drops_the_oldest_keeps_writing_and_survives_a_restart(tmp_path: Path,
                                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 24 item 6: ENOSPC crash-looped the onboard relay. Now the oldest segment goes, the write is retried,
    and a write that still fails is counted and reported, never raised."""
    import errno

    monkeypatch.setattr("rssiloc.services.relay.store.SEGMENT_BYTES", 1000)
    store = BatchStore(tmp_path)
    for seq in range(30):
        store.append(seq, b"p" * 100)
    real_write = BatchStore._write
    full = {"failures_left": 1}

    def write(self: BatchStore, seq: int, payload: bytes) -> bool:
        if full["failures_left"] > 0:
            full["failures_left"] -= 1
            if self._out is not None:
                self._out.write(b"\x07" * 13)  # a partial record, as a full disk leaves
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(self, seq, payload)

    monkeypatch.setattr(BatchStore, "_write", write)
    assert store.append(30, b"q" * 100)  # room made, written on the retry
    assert store.dropped_disk_full > 0 and 30 in store and 0 not in store
    full["failures_left"] = 10**6  # the disk stays full whatever is deleted
    assert not store.append(31, b"r" * 100) and store.write_errors == 1
    monkeypatch.setattr(BatchStore, "_write", real_write)
    store.close()
    with BatchStore(tmp_path) as again:  # a restart on the same directory opens, and writes again
        assert 30 in again and again.append(32, b"s" * 100)


def test_the_bound_drops_the_oldest_segment_and_counts_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("rssiloc.services.relay.store.SEGMENT_BYTES", 1000)
    with BatchStore(tmp_path, max_bytes=3000) as store:
        for seq in range(40):
            store.append(seq, b"p" * 100)
        assert store.dropped_bound > 0 and store.seqs()[-1] == 39
        assert store.seqs() == list(range(store.dropped_bound, 40))  # only the oldest went
    assert sum(p.stat().st_size for p in tmp_path.glob("seg-*.bin")) <= 3000 + 1000


def test_range_stops_at_the_byte_budget_but_gives_at_least_one(tmp_path: Path) -> None:
    with BatchStore(tmp_path) as store:
        for seq in range(10):
            store.append(seq, b"q" * 100)
        assert [s for s, _p in store.range(0, 9, 350)] == [0, 1, 2]
        assert [s for s, _p in store.range(4, 9, 0)] == [4]


@settings(max_examples=200, deadline=None)
@given(st.sets(st.integers(0, 60)), st.integers(-1, 60))
def test_gaps_are_exactly_the_missing_numbers(have: set[int], newest: int) -> None:
    ranges = catchup.gaps(have, newest)
    missing = {s for a, b in ranges for s in range(a, b + 1)}
    assert missing == set(range(newest + 1)) - have
    assert all(a <= b for a, b in ranges) and ranges == sorted(ranges)


def test_chunks_are_oldest_first_and_paced_to_the_share_of_the_link() -> None:
    pacer = catchup.Pacer(link_bps=57600, share=0.5, chunk_s=2.0)
    assert pacer.chunk_bytes == 7200  # 2 s of half of 7.2 kB/s
    assert catchup.next_chunk([(5, 9), (20, 400)], pacer.chunk_batches()) == (5, 9)
    assert catchup.next_chunk([(20, 4000)], 100) == (20, 119)
    # a chunk of 7200 bytes that took 0.5 s: wait until 2 s have passed since it began
    assert abs(pacer.wait_after(7200, 0.5) - 1.5) < 1e-9
    pacer.note(6000, 100)
    assert pacer.chunk_batches() == 120


def test_history_queries_are_rate_limited_with_a_burst() -> None:
    from rssiloc.services.relay.onboard import TokenBucket

    bucket = TokenBucket(10.0, 20)
    assert sum(bucket.take(0.0) for _ in range(50)) == 20  # a burst of 20, then refused
    assert bucket.take(0.1) and not bucket.take(0.1)  # one more every 0.1 s
    assert sum(bucket.take(100.0) for _ in range(50)) == 20  # refilled to the burst, not beyond

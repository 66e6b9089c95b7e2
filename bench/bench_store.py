"""The relay's onboard store (services/relay/store.py, CRC-checked segment files) against sqlite in WAL mode, the
well-kept embedded store issue 24 names, on the relay's workload:

    .venv/bin/python -m bench.bench_store [--batches 50000] [--bytes 300]

Each store gets the same `--batches` payloads of `--bytes` bytes (a relay batch of a few samples), appended one by
one with the same durability (each append reaches the OS before the call returns, fsync at most once a second:
BatchStore(sync_s=1); sqlite journal_mode=WAL, synchronous=NORMAL, one transaction per append). Measured: appends
per second, reopening the full store (what a restart costs), a gap query's range read of 1,000 batches, and what
survives one flipped bit 1% into the data file: intact batches, and corrupt ones served as if good (BatchStore's
CRC per record skips the bad one; sqlite checks its pages' structure, `PRAGMA integrity_check`, not the
payloads). The sqlite store here is the benchmark's own minimal one (one table seq -> payload), not shipped.
"""

from __future__ import annotations

import argparse
import os
import sqlite3
import tempfile
import time
from pathlib import Path

from rssiloc.services.relay.store import BatchStore


class SqliteStore:
    """seq -> payload in one WAL-mode table: the minimal equivalent of BatchStore's append/range/len."""

    def __init__(self, path: Path) -> None:
        self.db = sqlite3.connect(path, isolation_level=None)  # autocommit: one transaction per statement
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")
        self.db.execute("CREATE TABLE IF NOT EXISTS batch (seq INTEGER PRIMARY KEY, payload BLOB NOT NULL)")

    def append(self, seq: int, payload: bytes) -> None:
        self.db.execute("INSERT OR IGNORE INTO batch VALUES (?, ?)", (seq, payload))

    def range(self, first: int, last: int) -> list[tuple[int, bytes]]:
        return list(self.db.execute("SELECT seq, payload FROM batch WHERE seq BETWEEN ? AND ? ORDER BY seq",
                                    (first, last)))

    def __len__(self) -> int:
        return int(self.db.execute("SELECT count(*) FROM batch").fetchone()[0])

    def close(self) -> None:
        self.db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        self.db.close()


def flip_bit(path: Path, at: float = 0.01) -> None:
    with open(path, "r+b") as f:
        size = f.seek(0, os.SEEK_END)
        f.seek(int(size * at))
        b = f.read(1)
        f.seek(int(size * at))
        f.write(bytes([b[0] ^ 0x10]))


def bench_segments(root: Path, payloads: list[bytes]) -> dict[str, object]:
    d = root / "segments"
    t0 = time.perf_counter()
    with BatchStore(d, sync_s=1.0) as st:
        for i, p in enumerate(payloads):
            st.append(i, p)
    append_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    st = BatchStore(d)
    reopen_s = time.perf_counter() - t0
    mid = len(payloads) // 2
    t0 = time.perf_counter()
    got = list(st.range(mid, mid + 999, 1 << 30))
    range_s = time.perf_counter() - t0
    assert len(got) == 1000
    st.close()
    flip_bit(sorted(d.glob("seg-*.bin"))[0])
    with BatchStore(d) as st:
        back = list(st.range(0, len(payloads), 1 << 40))
    return {"append_per_s": len(payloads) / append_s, "reopen_ms": reopen_s * 1e3, "range_ms": range_s * 1e3,
            "after_flip": intact(back, payloads)}


def intact(back: list[tuple[int, bytes]], payloads: list[bytes]) -> str:
    """What a full read returns after the flip: intact batches, and wrong ones served as if good."""
    good = sum(payloads[s] == b for s, b in back)
    return f"{good} of {len(payloads)} intact, {len(back) - good} served corrupt"


def bench_sqlite(root: Path, payloads: list[bytes]) -> dict[str, object]:
    path = root / "store.sqlite"
    t0 = time.perf_counter()
    st = SqliteStore(path)
    for i, p in enumerate(payloads):
        st.append(i, p)
    append_s = time.perf_counter() - t0
    st.close()
    t0 = time.perf_counter()
    st = SqliteStore(path)
    n = len(st)
    reopen_s = time.perf_counter() - t0
    assert n == len(payloads)
    mid = len(payloads) // 2
    t0 = time.perf_counter()
    got = st.range(mid, mid + 999)
    range_s = time.perf_counter() - t0
    assert len(got) == 1000
    st.close()
    flip_bit(path)
    try:
        st = SqliteStore(path)
        check = str(st.db.execute("PRAGMA integrity_check").fetchone()[0])
        after = f"{intact(st.range(0, len(payloads)), payloads)}; integrity_check: {check[:60]}"
        st.close()
    except sqlite3.DatabaseError as exc:
        after = f"unreadable: {exc}"
    return {"append_per_s": len(payloads) / append_s, "reopen_ms": reopen_s * 1e3, "range_ms": range_s * 1e3,
            "after_flip": after}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_store", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batches", type=int, default=50_000)
    p.add_argument("--bytes", type=int, default=300)
    args = p.parse_args(argv)
    payloads = [os.urandom(args.bytes) for _ in range(args.batches)]
    print(f"{args.batches} batches of {args.bytes} bytes, one append at a time (sqlite {sqlite3.sqlite_version})\n")
    print("| store | appends/s | reopen ms | range of 1,000 ms | one flipped bit 1% in |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for name, fn in (("segments (BatchStore)", bench_segments), ("sqlite WAL", bench_sqlite)):
            r = fn(Path(tmp), payloads)
            print(f"| {name} | {r['append_per_s']:.0f} | {r['reopen_ms']:.0f} | {r['range_ms']:.1f} | "
                  f"{r['after_flip']} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

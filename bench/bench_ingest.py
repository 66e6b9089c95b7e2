"""ingest throughput: sustained RSSI_SCAN/s from UDP to Zenoh on loopback, and the in-process cost per scan.

1. in-process: framing + CRC + decode + validation + JSON payload of a 3-channel RSSI_SCAN, no Zenoh;
2. end to end: a sender (this process) -> UDP -> `rssiloc ingest` (a process, Zenoh client) -> router (a process)
   -> a subscriber (this process) counting the samples; the sender keeps at most WINDOW scans in flight, so the
   figure is what ingest sustains, not what a socket buffer absorbs;
3. the real ArduPilot tlogs of ../shared/data (skipped if absent): frames/s of a one-shot conversion, in-process.

Goal (issue 4): >= 5,000 scans/s end to end (the paper's 57,600 bps telemetry radio carries at most ~180 scans/s).

    .venv/bin/python -m bench.bench_ingest [--scans N]
"""

from __future__ import annotations

import argparse
import functools
import logging
import socket
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rssiloc.schemas.validation import encode
from rssiloc.services.ingest.decoder import Decoder
from rssiloc.services.ingest.reader import MessageReader
from rssiloc.services.ingest.sources import TlogSource
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.bus.processes import LocalBus, free_port
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect

CHANNELS = 3
WINDOW = 2000  # scans in flight: well inside the ingest socket buffer
NO = 32767
TLOGS = Path(__file__).resolve().parents[2] / "shared" / "data" / "ardupilot-tlogs"


def frames(n: int) -> list[bytes]:
    mod = mavlink_dialect.load()
    mav = mod.MAVLink(None, srcSystem=1, srcComponent=158)
    return [bytes(mav.rssi_scan_encode(1_700_000_000_000_000 + i * 10_000, 473_977_000 + i, 85_455_000 + i,
                                       500_000, 100_000, [-7000 - i % 500, -6000, -5000] + [NO] * 5).pack(mav))
            for i in range(n)]


def quiet_counters() -> Counters:
    logger = logging.getLogger("bench")
    logger.disabled = True
    return Counters(logger)


def in_process(data: list[bytes]) -> float:
    counters = quiet_counters()
    reader, decoder = MessageReader(counters), Decoder(counters)
    t0 = time.perf_counter()
    for d in data:
        for m in reader.unit(d):
            for _key, msg in decoder.on_message(m):
                encode(msg)
    return len(data) / (time.perf_counter() - t0)


def end_to_end(data: list[bytes]) -> tuple[float, int]:
    with tempfile.TemporaryDirectory() as tmp:
        bus = LocalBus.start_router(Path(tmp))
        try:
            port = free_port(socket.SOCK_DGRAM)
            count = [0]
            cond = threading.Condition()

            def on_sample(_s: Any) -> None:
                with cond:
                    count[0] += 1
                    if count[0] % 300 == 0 or count[0] >= CHANNELS * len(data):
                        cond.notify_all()

            def at_least(n: int) -> Callable[[], bool]:
                return lambda: count[0] >= n

            bus.session.declare_subscriber("rssiloc/*/rssi/*", on_sample)
            proc = bus.start("ingest", "rssiloc.services.ingest", "--mavlink", f"udpin:127.0.0.1:{port}",
                             "--log-level", "WARNING")
            bus.wait_alive("ingest", proc=proc)
            tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            t0 = time.perf_counter()
            for i, d in enumerate(data):
                tx.sendto(d, ("127.0.0.1", port))
                if i % 100 == 99:
                    with cond:
                        cond.wait_for(at_least(CHANNELS * (i + 1 - WINDOW)), timeout=30)
            with cond:
                cond.wait_for(at_least(CHANNELS * len(data)), timeout=60)
            elapsed = time.perf_counter() - t0
            tx.close()
            return len(data) / elapsed, count[0]
        finally:
            bus.close()


def tlogs() -> None:
    if not TLOGS.is_dir():
        print(f"tlogs: {TLOGS} absent, skipped")
        return
    for path in sorted(TLOGS.glob("*.tlog")):
        counters = quiet_counters()
        reader, decoder = MessageReader(counters), Decoder(counters)
        source = TlogSource(str(path), "asfast", functools.partial(counters.reject, "garbage"))
        t0 = time.perf_counter()
        while (chunks := source.read(0.1)) is not None:
            for chunk in chunks:
                for m in reader.unit(chunk):
                    decoder.on_message(m)
        dt = time.perf_counter() - t0
        snap = counters.snapshot()
        print(f"tlog {path.name}: {snap['frames']} frames in {dt:.2f} s = {snap['frames'] / dt:,.0f} frames/s, "
              f"{snap.get('positions', 0)} positions, rejected "
              f"{ {k: v for k, v in snap.items() if k.startswith('rejected_')} }")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scans", type=int, default=30_000)
    args = parser.parse_args()
    data = frames(args.scans)
    rate = in_process(data)
    print(f"in-process (frame -> checked samples -> JSON, no Zenoh): {rate:,.0f} scans/s ({1e6 / rate:.0f} us/scan, "
          f"{CHANNELS} channels)")
    rate, got = end_to_end(data)
    print(f"UDP -> ingest -> Zenoh -> subscriber: {rate:,.0f} scans/s sustained ({rate * CHANNELS:,.0f} samples/s), "
          f"{got}/{CHANNELS * len(data)} samples received; goal >= 5,000 scans/s")
    tlogs()


if __name__ == "__main__":
    main()

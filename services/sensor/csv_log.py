"""The sensor's own log of its windows: a CSV of time_utc, channel, rssi_dbm that `rssiloc join` reads beside any
flight log (`.bin`, `.ulg`, `.tlog`). A new file only: an existing one is never overwritten."""

from __future__ import annotations

import logging
from datetime import UTC, datetime
from pathlib import Path

from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.mavlink.companion_link import Scan

log = logging.getLogger("rssiloc.sensor")
HEADER = "time_utc,channel,rssi_dbm\n"


def utc_stamp(t_ns: int) -> str:
    """UNIX ns -> ISO 8601 UTC to the microsecond, e.g. 2024-05-01T09:00:00.250000Z (exact: integer arithmetic)."""
    s, ns = divmod(t_ns, 10**9)
    return datetime.fromtimestamp(s, UTC).strftime("%Y-%m-%dT%H:%M:%S") + f".{ns // 1000:06d}Z"


class CsvLog:
    """Appends one row per channel with a reading for each window, flushed per window, so a power cut loses at
    most the window being written. A write that fails (disk full) is counted and logged, never raised."""

    def __init__(self, path: Path, counters: Counters) -> None:
        self.path, self.counters = path, counters
        self.file = path.open("x", encoding="utf-8", newline="")  # "x": refuses a file that exists
        self.file.write(HEADER)
        self.file.flush()
        self._warned = False

    def write(self, scan: Scan) -> None:
        rows = "".join(f"{utc_stamp(scan.t_ns)},{ch},{v:.2f}\n" for ch, v in enumerate(scan.values) if v is not None)
        try:
            self.file.write(rows)
            self.file.flush()
            self.counters.add("csv_rows", rows.count("\n"))
        except OSError as exc:
            self.counters.add("csv_errors")
            if not self._warned:
                self._warned = True
                log.warning("--csv-log %s: %s (counted as csv_errors; the service goes on)", self.path, exc)

    def close(self) -> None:
        try:
            self.file.close()
        except OSError as exc:
            log.warning("--csv-log %s: %s", self.path, exc)

"""services/sensor/csv_log.py: exact UTC stamps, one row per channel with a reading, read back by the offline RSSI
log reader that `rssiloc join` uses, an existing file refused, a failing disk counted and survived."""

from __future__ import annotations

import errno
import logging
from pathlib import Path

import numpy as np
import pytest

from rssiloc.services.offline.rssi_logs import load_rssi_log
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.mavlink.companion_link import Scan
from rssiloc.services.sensor.csv_log import CsvLog, utc_stamp


def test_stamps_are_exact_to_the_microsecond() -> None:
    assert utc_stamp(1_714_554_000_250_000_999) == "2024-05-01T09:00:00.250000Z"
    assert utc_stamp(0) == "1970-01-01T00:00:00.000000Z"


def test_rows_read_back_as_the_join_reads_them(tmp_path: Path) -> None:
    path, counters = tmp_path / "log.csv", Counters(logging.getLogger("test"))
    log = CsvLog(path, counters)
    t0 = 1_714_554_000 * 10**9
    log.write(Scan(t0, (-61.25, None, -70.0, None, None, None, None, None), 3))
    log.write(Scan(t0 + 10**9, (None,) * 8, 0))  # a window without readings: no row
    log.write(Scan(t0 + 2 * 10**9, (-60.0, None, None, None, None, None, None, -99.99), 2))
    log.close()
    assert counters.snapshot()["csv_rows"] == 4
    back = load_rssi_log(path, [])
    assert back.kind and list(back.channel) == [0, 2, 0, 7]
    np.testing.assert_allclose(back.t_s, [t0 / 1e9, t0 / 1e9, t0 / 1e9 + 2, t0 / 1e9 + 2])
    np.testing.assert_allclose(back.rssi_db, [-61.25, -70.0, -60.0, -99.99])


def test_an_existing_file_is_never_opened_for_writing(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    path.write_text("precious\n")
    with pytest.raises(FileExistsError):
        CsvLog(path, Counters(logging.getLogger("test")))
    assert path.read_text() == "precious\n"


class FullDisk:
    def write(self, text: str) -> int:
        raise OSError(errno.ENOSPC, "No space left on device")

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


def test_a_full_disk_is_counted_and_the_sensor_goes_on(tmp_path: Path) -> None:
    counters = Counters(logging.getLogger("test"))
    log = CsvLog(tmp_path / "log.csv", counters)
    log.file.close()
    log.file = FullDisk()  # type: ignore[assignment]  # the point: every write fails as on a full disk
    for k in range(3):
        log.write(Scan(k * 10**9 + 1_714_554_000 * 10**9, (-60.0,) + (None,) * 7, 1))
    log.close()
    assert counters.snapshot()["csv_errors"] == 3 and "csv_rows" not in counters.snapshot()

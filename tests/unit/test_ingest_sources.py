"""Sources: a serial device (a pty) that is read and then disappears; a damaged .tlog record is skipped."""

from __future__ import annotations

import os
import struct
import tty
from pathlib import Path

from rssiloc.services.ingest.sources import SerialSource, TlogSource, open_source


def test_serial_pty_read_then_device_disappears() -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    errors: list[str] = []
    src = open_source(os.ttyname(slave) + ",57600", on_error=errors.append)
    assert isinstance(src, SerialSource)
    try:
        assert src.ensure_open()
        os.write(master, b"\xfd\x01\x02")
        got = b""
        for _ in range(20):
            got += b"".join(src.read(0.5) or [])
            if len(got) >= 3:
                break
        assert got == b"\xfd\x01\x02" and src.generation == 1
        os.close(master)
        for _ in range(5):
            assert src.read(0.2) == []  # never raises: the loss is reported and retried
            if errors:
                break
        assert errors and "serial" in errors[0]
    finally:
        src.close()
        os.close(slave)


def test_tlog_damaged_record_is_skipped_and_reported(tmp_path: Path) -> None:
    frame = bytes([0xFE, 0, 0, 1, 1, 0, 0x12, 0x34])
    path = tmp_path / "x.tlog"
    path.write_bytes(struct.pack(">Q", 1) + frame + b"\x00\x01\x02" + struct.pack(">Q", 2) + frame)
    garbage: list[str] = []
    src = TlogSource(str(path), "asfast", garbage.append)
    assert src.read(0.1) == [frame, frame]
    assert src.read(0.1) is None
    assert len(garbage) == 1

"""`rssiloc simulate --sensor-serial PATH`: the paper's microcontroller on a serial line instead of RSSI_SCAN.

Each RSSI_SCAN the simulated onboard computer would send becomes one line per channel with a reading,
`{channel},{rssi_dbm}` (0.5 dB steps, `-71.5`), CRLF-terminated as Arduino's `Serial.println` writes, at the scan's
instant; every other frame goes to the MAVLink link unchanged. So `rssiloc sensor --serial PATH` reads what a real
sensor would print, and the whole onboard chain (sensor -> MAVLink -> ingest -> estimator) runs on the simulator.

PATH: an existing terminal device (a real serial port, or a USB-serial loopback) is opened and written; a PATH
that does not exist becomes a pseudo-terminal, `PATH` a symbolic link to its slave side (as socat's `pty,link=`),
removed at exit. Writes never block the flight: a line the terminal cannot take now is dropped and counted.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import stat
import tty
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect

log = logging.getLogger("rssiloc.simulator.sensor_serial")
INT16_MAX = 2**15 - 1  # RSSI_SCAN: no reading on this channel


def line(channel: int, rssi_centi: int) -> bytes:
    """One microcontroller line: channel, dBm (one decimal: the sensor's 0.5 dB steps)."""
    return f"{channel},{rssi_centi / 100.0:.1f}\r\n".encode()


def check_path(path: Path) -> None:
    """ValueError unless `path` is a terminal device, or free for the pseudo-terminal's link."""
    if path.exists() and not stat.S_ISCHR(path.stat().st_mode):
        raise ValueError(f"--sensor-serial {path}: exists and is not a terminal device")
    if not path.exists() and (path.is_symlink() or not path.parent.is_dir()):
        raise ValueError(f"--sensor-serial {path}: a dangling link, or no such directory {path.parent}")


class SensorSerial:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.link: Path | None = None
        self._keep: int | None = None  # the pty's slave, held open so the pty never hangs up
        check_path(path)
        if path.exists():
            self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
            tty.setraw(self.fd)
        else:
            self.fd, self._keep = os.openpty()
            tty.setraw(self._keep)  # no echo, no line editing: the reader sees the bytes as written
            os.set_blocking(self.fd, False)
            path.symlink_to(os.ttyname(self._keep))
            self.link = path
        self._mav = mavlink_dialect.load().MAVLink(None)
        self._scan_id = int(mavlink_dialect.load().MAVLINK_MSG_ID_RSSI_SCAN).to_bytes(3, "little")
        self.lines = self.dropped = 0
        log.info("sensor lines on %s%s", path, f" -> {os.ttyname(self._keep)}" if self._keep is not None else "")

    def wrap(self, write: Callable[[bytes], Any]) -> Callable[[bytes], None]:
        """A link writer that turns RSSI_SCAN frames into lines on the serial side and passes every other on."""
        def out(buf: bytes) -> None:
            if buf[7:10] != self._scan_id:
                write(buf)
                return
            msg = self._mav.decode(bytearray(buf))
            for channel, raw in enumerate(msg.rssi):
                if raw != INT16_MAX:
                    self._write(line(channel, raw))
        return out

    def _write(self, data: bytes) -> None:
        try:
            os.write(self.fd, data)
            self.lines += 1
        except OSError as exc:  # the terminal's buffer is full (nobody reads) or it hung up
            if exc.errno not in (errno.EAGAIN, errno.EIO):
                raise
            self.dropped += 1

    def close(self) -> None:
        for fd in (self.fd, self._keep):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        if self.link is not None:
            with contextlib.suppress(OSError):
                self.link.unlink()
        log.info("sensor lines: %d written, %d dropped (nobody reading)", self.lines, self.dropped)

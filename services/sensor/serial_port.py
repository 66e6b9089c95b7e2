"""A serial port that survives its device: opened with pyserial, read without blocking, closed and reopened every
RECONNECT_S when it disappears (a USB-serial adapter unplugged, a microcontroller's reset re-enumerating it).

Counters (the caller's): `disconnects` (the open port failed), `reopens` (opened again after a disconnect or a
failed open), `open_failures` (each failed attempt), `bytes`.
"""

from __future__ import annotations

import contextlib
import logging
import time

import serial

from rssiloc.services.runtime.bus.counters import Counters

log = logging.getLogger("rssiloc.sensor.serial")
RECONNECT_S = 0.25  # how often a missing device is tried again: an open() of a missing path costs nothing, and
# every fraction of a second waited is readings lost (the port's input is flushed on open)
READ_MAX = 4096


class SerialPort:
    def __init__(self, device: str, baud: int, counters: Counters) -> None:
        self.device, self.baud, self.counters = device, baud, counters
        self.port: serial.Serial | None = None
        self._next_open = 0.0
        self._opened_before = False
        self._failed = False

    def fileno(self) -> int | None:
        return self.port.fileno() if self.port is not None else None

    def ensure_open(self) -> bool:
        if self.port is not None:
            return True
        now = time.monotonic()
        if now < self._next_open:
            return False
        self._next_open = now + RECONNECT_S
        try:
            self.port = serial.Serial(self.device, self.baud, timeout=0, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            self.counters.add("open_failures")
            if not self._failed:
                log.warning("cannot open %s: %s (retrying every %.0f s)", self.device, exc, RECONNECT_S)
            self._failed = True
            return False
        if self._opened_before or self._failed:
            self.counters.add("reopens")
        log.info("opened %s at %d baud", self.device, self.baud)
        self._opened_before, self._failed = True, False
        return True

    def read(self) -> bytes | None:
        """What has arrived (b"" when nothing), or None when the port is closed or just failed."""
        if not self.ensure_open():
            return None
        assert self.port is not None
        try:
            data = bytes(self.port.read(READ_MAX))
        except (serial.SerialException, OSError) as exc:
            self.counters.add("disconnects")
            log.warning("%s: %s: closed, reopening", self.device, exc)
            self.close()
            self._failed = True
            return None
        self.counters.add("bytes", len(data))
        return data

    def close(self) -> None:
        if self.port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                self.port.close()
            self.port = None

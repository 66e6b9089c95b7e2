"""Receivers as sources of readings `(t_ns, channel, dB)`: a serial microcontroller, rtl_power CSV, raw IQ, a
live SDR. Each source has `fileno()` (what to wait on; None = nothing to wait for), `poll(now) -> list[Reading] |
None` (None: the input ended) and `live` (readings are stamped on arrival by `now()`, the source clock; a file's
readings carry their own times). Nothing a source reads can raise out of `poll`: bad input is counted.

Counters: `lines`, `readings`, `rejected_garbage` (a line that is not the protocol or not rtl_power's format),
`rejected_nan`, `rejected_channel`, `blank_lines`, `partial_lines` (cut by a disconnect), `overlong_lines`,
`rejected_band_partial` (a hop that covers part of a band), plus the serial port's (serial_port.py).
"""

from __future__ import annotations

import logging
import math
import os
import select
import sys
from collections.abc import Callable
from datetime import datetime
from typing import Protocol

from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.sensor import rtl_power
from rssiloc.services.sensor.bands import Band
from rssiloc.services.sensor.iq import FORMATS, ChannelPower, decode
from rssiloc.services.sensor.lines import LineParser, LineSplitter
from rssiloc.services.sensor.serial_port import SerialPort

log = logging.getLogger("rssiloc.sensor")
Reading = tuple[int, int, float]  # source time (UNIX ns), channel 0..7, dB (dBm or dBFS)
Now = Callable[[], int]
PIPE_READ = 1 << 16  # a pipe's whole buffer
FILE_READ = 1 << 20


class Source(Protocol):
    live: bool

    def fileno(self) -> int | None: ...

    def poll(self, now: Now) -> list[Reading] | None: ...

    def close(self) -> None: ...


def _count_lines(splitter: LineSplitter, counters: Counters) -> None:
    """Move the splitter's own tallies into the counters."""
    if splitter.overlong:
        counters.add("overlong_lines", splitter.overlong)
        splitter.overlong = 0
    if splitter.partial:
        counters.add("partial_lines", splitter.partial)
        splitter.partial = 0


def parse_lines(lines: list[str], parser: LineParser, t_ns: int, counters: Counters) -> list[Reading]:
    out: list[Reading] = []
    for line in lines:
        counters.add("lines")
        got = parser.parse(line)
        if isinstance(got, str):
            if got == "blank":
                counters.add("blank_lines")
            else:
                counters.reject(got, repr(line[:80]))
            continue
        out.append((t_ns, got[0], got[1]))
    return out


class SerialSource:
    """`--serial DEVICE[,BAUD]`: one reading per line of the microcontroller, stamped on arrival."""

    live = True

    def __init__(self, device: str, baud: int, parser: LineParser, counters: Counters) -> None:
        self.port = SerialPort(device, baud, counters)
        self.parser, self.counters = parser, counters
        self.splitter = LineSplitter()

    def fileno(self) -> int | None:
        return self.port.fileno()

    def poll(self, now: Now) -> list[Reading]:
        data = self.port.read()
        if data is None:
            self.splitter.cut()
            _count_lines(self.splitter, self.counters)
            return []
        lines = self.splitter.feed(data) if data else []
        _count_lines(self.splitter, self.counters)
        return parse_lines(lines, self.parser, now(), self.counters)

    def close(self) -> None:
        self.port.close()


class _Stream:
    """A byte stream: stdin (`-`) or a FIFO (both live: stamped on arrival), or a regular file (read at once). A
    FIFO is opened for reading and writing, so it never reads as ended: a writer that stops and starts again (an
    rtl_power restarted by its supervisor) is read again; stdin ends with its writer."""

    def __init__(self, path: str) -> None:
        if path == "-":
            self.fd = sys.stdin.buffer.fileno()
            self.live = True
        else:
            self.live = not os.path.isfile(path)
            self.fd = os.open(path, (os.O_RDWR if self.live else os.O_RDONLY) | os.O_NONBLOCK)
        os.set_blocking(self.fd, False)
        self.ended = False

    def read(self) -> bytes | None:
        """Bytes now available (b"" none yet), None at the end."""
        if self.ended:
            return None
        if self.live and not select.select([self.fd], [], [], 0)[0]:
            return b""
        try:
            data = os.read(self.fd, PIPE_READ if self.live else FILE_READ)
        except BlockingIOError:
            return b""
        if not data:
            self.ended = True
            return None
        return data

    def close(self) -> None:
        if self.fd != sys.stdin.buffer.fileno():
            os.close(self.fd)


class RtlPowerSource:
    """`--rtl-power -|FILE`: rtl_power CSV; a pipe's lines are stamped on arrival, a file's by their own date and
    time (the local time rtl_power wrote: set TZ as it was)."""

    def __init__(self, path: str, bands: list[Band], counters: Counters, linear: bool = False) -> None:
        self.stream = _Stream(path)
        self.live = self.stream.live
        self.bands, self.counters, self.linear = bands, counters, linear
        self.splitter = LineSplitter(max_line=rtl_power.MAX_LINE)

    def fileno(self) -> int | None:
        return self.stream.fd if self.live else None

    def poll(self, now: Now) -> list[Reading] | None:
        data = self.stream.read()
        if data is None:
            self.splitter.cut()
            _count_lines(self.splitter, self.counters)
            return None
        lines = self.splitter.feed(data)
        _count_lines(self.splitter, self.counters)
        out: list[Reading] = []
        t_live = now() if self.live and lines else 0
        for line in lines:
            if not line.strip():
                self.counters.add("blank_lines")
                continue
            self.counters.add("lines")
            try:
                hop = rtl_power.parse_line(line, self.linear)
            except rtl_power.CsvError as exc:
                self.counters.reject("garbage", f"{exc}: {line[:80]!r}")
                continue
            t_ns = t_live if self.live else _local_ns(hop.stamp)
            partial = [b for b in self.bands if b.low_hz < hop.high_hz and b.high_hz > hop.low_hz
                       and not (b.low_hz >= hop.low_hz and b.high_hz <= hop.high_hz)]
            for b in partial:
                self.counters.reject("band_partial", f"channel {b.channel}: hop {hop.low_hz:.0f}..{hop.high_hz:.0f}")
            out += [(t_ns, ch, db) for ch, db in rtl_power.band_powers_db(hop, self.bands)]
        return out

    def close(self) -> None:
        self.stream.close()


def _local_ns(stamp: datetime) -> int:
    return round(stamp.timestamp() * 1e9)  # a naive datetime is local time


class IqSource:
    """`--iq -|FILE`: raw IQ (cu8 or cf32) -> one reading per channel per integration period. A pipe's readings
    are stamped on arrival (less half a period: the period's middle); a file's at start + sample count / rate."""

    def __init__(self, path: str, fmt: str, power: ChannelPower, counters: Counters, start_ns: int | None) -> None:
        self.stream = _Stream(path)
        self.live = self.stream.live
        self.fmt, self.power, self.counters = fmt, power, counters
        self.width = FORMATS[fmt]
        self.rest = b""
        self.samples = 0  # complex samples consumed
        period = power.fft_size * power.blocks_per_reading
        self.period_ns = round(period / power.sample_rate_hz * 1e9)
        if start_ns is None and not self.live:
            size = os.fstat(self.stream.fd).st_size // self.width
            start_ns = os.fstat(self.stream.fd).st_mtime_ns - round(size / power.sample_rate_hz * 1e9)
        self.start_ns = start_ns or 0
        self.readings = 0

    def fileno(self) -> int | None:
        return self.stream.fd if self.live else None

    def poll(self, now: Now) -> list[Reading] | None:
        data = self.stream.read()
        if data is None:
            if self.rest:
                self.counters.add("partial_samples")
            return None
        if not data:
            return []
        buf = self.rest + data
        whole = len(buf) // self.width * self.width
        self.rest = buf[whole:]
        if not whole:
            return []
        x = decode(memoryview(buf)[:whole], self.fmt)
        self.samples += x.size
        powers = self.power.feed(x)
        out: list[Reading] = []
        t_arrival = now() if self.live else 0
        for row in powers:
            self.readings += 1
            t_ns = (t_arrival - self.period_ns // 2 if self.live
                    else self.start_ns + self.readings * self.period_ns - self.period_ns // 2)
            out += power_readings(t_ns, self.power.bands, row.tolist(), self.counters)
        return out

    def close(self) -> None:
        self.stream.close()


def power_readings(t_ns: int, bands: list[Band], powers: list[float], counters: Counters) -> list[Reading]:
    """Linear band powers -> dB readings; a power that is not finite and positive (NaN or inf samples, an all-zero
    capture) is counted (`rejected_nan`), never a reading."""
    out: list[Reading] = []
    for band, p in zip(bands, powers, strict=True):
        if p > 0 and math.isfinite(p):
            out.append((t_ns, band.channel, 10.0 * math.log10(p)))
        else:
            counters.reject("nan", f"channel {band.channel}: band power {p}")
    return out

"""Readings -> one scan per time window (the paper's Arduino keeps the maximum of each 1 s window), no I/O.

Windows tile source time in `window_s` steps; the grid's phase is set by the first reading, half a window before
it, so that a source reporting once per window (the paper's microcontroller, at 1 Hz) falls in the middle of each
window and clock jitter never puts two reports into one window. Each channel's readings in a window are reduced by
`max` (default, the paper's), `mean` (of linear power: the window's mean power), `median` or `p90` (of the dB
values). A scan's time is the mean time of the readings it holds: for one report per window, that report's time.

A window closes when a reading of a later window arrives or when `tick(now)` passes its end plus `grace_s` (late
readings still on their way through a pipe). A reading older than the open window is dropped (`late`); one more
than `MAX_AHEAD_S` ahead of it is a clock jump: the open window is emitted and the grid starts afresh there.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rssiloc.services.runtime.mavlink.companion_link import Scan
from rssiloc.services.sensor.bands import MAX_CHANNELS

__all__ = ["REDUCERS", "Scan", "Windower"]

MAX_AHEAD_S = 30.0  # as ingest's time guard: further ahead is a clock jump, not the next window


def _mean_power(v: list[float]) -> float:
    return 10.0 * math.log10(float(np.mean(np.power(10.0, np.asarray(v) / 10.0))))


REDUCERS: dict[str, Callable[[list[float]], float]] = {
    "max": max,
    "mean": _mean_power,
    "median": lambda v: float(np.median(v)),
    "p90": lambda v: float(np.percentile(v, 90)),
}


@dataclass
class Windower:
    window_s: float = 1.0
    reduce: str = "max"
    grace_s: float = 0.2
    late: int = 0
    jumps: int = 0
    _phase_ns: int | None = field(default=None, init=False)
    _index: int | None = field(default=None, init=False)  # the open window
    _closed: int | None = field(default=None, init=False)  # the newest closed window
    _values: list[list[float]] = field(default_factory=lambda: [[] for _ in range(MAX_CHANNELS)], init=False)
    _t_sum: int = field(default=0, init=False)
    _count: int = field(default=0, init=False)

    @property
    def _w_ns(self) -> int:
        return round(self.window_s * 1e9)

    def _window_of(self, t_ns: int) -> int:
        assert self._phase_ns is not None
        return (t_ns - self._phase_ns) // self._w_ns

    def add(self, t_ns: int, channel: int, value: float) -> list[Scan]:
        """One reading (source time, channel 0..7, dB) -> the scans of the windows it closes."""
        out: list[Scan] = []
        if self._phase_ns is None:
            self._phase_ns = t_ns - self._w_ns // 2
        k = self._window_of(t_ns)
        newest = self._index if self._index is not None else self._closed
        if newest is not None and abs(k - newest) * self.window_s > MAX_AHEAD_S:  # a clock jump, either way
            self.jumps += 1
            out += self.restart()
            self._phase_ns = t_ns - self._w_ns // 2
            k = self._window_of(t_ns)
        elif (self._closed is not None and k <= self._closed) or (self._index is not None and k < self._index):
            self.late += 1
            return out
        elif self._index is not None and k > self._index:
            out += self.flush()
        self._index = k
        self._values[channel].append(value)
        self._t_sum += t_ns
        self._count += 1
        return out

    def _end_ns(self, k: int) -> int:
        assert self._phase_ns is not None
        return self._phase_ns + (k + 1) * self._w_ns

    def tick(self, now_ns: int) -> list[Scan]:
        """The source clock reads `now_ns`: the open window closes once its end + grace has passed."""
        if self._index is not None and now_ns >= self._end_ns(self._index) + round(self.grace_s * 1e9):
            return self.flush()
        return []

    def flush(self) -> list[Scan]:
        """Close the open window (end of input, a new time base)."""
        if self._index is None or self._count == 0:
            self._index = None
            return []
        self._closed, self._index = self._index, None
        fn = REDUCERS[self.reduce]
        values = tuple(fn(v) if v else None for v in self._values)
        scan = Scan(self._t_sum // self._count, values, self._count)
        for v in self._values:
            v.clear()
        self._t_sum = self._count = 0
        return [scan]

    def restart(self) -> list[Scan]:
        """A new time base (the autopilot's clock appeared): emit the open window, forget the grid."""
        out = self.flush()
        self._phase_ns = self._index = self._closed = None
        return out

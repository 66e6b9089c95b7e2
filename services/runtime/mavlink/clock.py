"""Source time for readings that carry none (a serial line, a pipe): the autopilot's clock once a SYSTEM_TIME has
been heard, the host's clock before that. No I/O: the caller passes the host's monotonic and wall clocks.

The autopilot clock at host instant m is max_i U_i + r (m - m_i) over the last few SYSTEM_TIMEs (U_i its UNIX time,
m_i when it was heard; the least delayed one wins), r the autopilot clock's rate against the host's over them (1 for
a real autopilot; N when the simulator flies at N x real time). SYSTEM_TIME also maps GLOBAL_POSITION_INT's boot
milliseconds to UNIX time.
A SYSTEM_TIME before 2015 (no GPS time yet: ArduPilot sends 0) is ignored; one that moves the mapping by more than
`JUMP_S` starts the rate estimate afresh (a reboot, a GPS week fix, a restarted simulator).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

UNIX_2015_US = 1_420_070_400 * 10**6  # SYSTEM_TIME before this is an unset clock, as ingest rules
HISTORY = 8  # SYSTEM_TIMEs the rate is measured over: 8 s at ArduPilot's 1 Hz
MIN_SPAN_S = 0.05  # host time those must span before a rate is measured (rate 1 until then)
RATE_LIMITS = (0.5, 1e6)  # the slowest and fastest autopilot clock believed; outside is a jump
JUMP_S = 2.0  # a SYSTEM_TIME this far from the predicted time is a new time base


@dataclass
class SourceClock:
    history: deque[tuple[int, int]] = field(default_factory=lambda: deque(maxlen=HISTORY))  # (host mono ns, unix ns)
    boot_offset_ns: int | None = None  # unix ns - boot ns, from the newest SYSTEM_TIME
    jumps: int = 0

    @property
    def synced(self) -> bool:
        return bool(self.history)

    @property
    def state(self) -> int:
        """0 host clock, 1 one SYSTEM_TIME (rate assumed 1), 2 rate measured: a window grid is laid anew on each
        change, so that its phase comes from readings timed by the settled clock."""
        if not self.history:
            return 0
        return 2 if (self.history[-1][0] - self.history[0][0]) / 1e9 >= MIN_SPAN_S else 1

    def rate(self) -> float:
        if len(self.history) < 2:
            return 1.0
        (m0, u0), (m1, u1) = self.history[0], self.history[-1]
        if (m1 - m0) / 1e9 < MIN_SPAN_S:
            return 1.0
        return (u1 - u0) / (m1 - m0)

    def on_system_time(self, mono_ns: int, time_unix_usec: int, time_boot_ms: int) -> bool:
        """A SYSTEM_TIME heard at host instant `mono_ns`; False when ignored (the autopilot has no UNIX time)."""
        if time_unix_usec < UNIX_2015_US:
            return False
        unix_ns = time_unix_usec * 1000
        if self.history:
            predicted = self.now(mono_ns, 0)
            if abs(unix_ns - predicted) / 1e9 > JUMP_S * max(1.0, self.rate()):
                self.jumps += 1
                self.history.clear()
        self.history.append((mono_ns, unix_ns))
        r = self.rate()
        if not RATE_LIMITS[0] <= r <= RATE_LIMITS[1]:
            self.jumps += 1
            self.history.clear()
            self.history.append((mono_ns, unix_ns))
        self.boot_offset_ns = unix_ns - time_boot_ms * 1_000_000
        return True

    def now(self, mono_ns: int, wall_ns: int) -> int:
        """Source time, UNIX ns, at host instant (`mono_ns`, `wall_ns`): the autopilot's if synced, else wall."""
        if not self.history:
            return wall_ns
        r = self.rate()
        # each SYSTEM_TIME bounds the clock from below (it left the autopilot before it was heard): the largest
        # bound is the one that spent least time on the way, so a late frame never drags the clock back
        return max(u + round((mono_ns - m) * r) for m, u in self.history)

    def boot_to_unix_ns(self, time_boot_ms: int) -> int | None:
        return None if self.boot_offset_ns is None else self.boot_offset_ns + time_boot_ms * 1_000_000

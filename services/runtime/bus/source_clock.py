"""A service's source clock (the newest source time it has seen, UNIX ns) that one wild timestamp cannot move.

A message dated far ahead of the others (a year: a bad GPS week, a forged or corrupted frame) would otherwise become
"now" for good: every genuine message after it looks stale and nothing plans again until a restart. Rule: a time
more than JUMP_S ahead of the clock is held as a candidate and refused; it moves the clock only once CONFIRM
consecutive observations agree with it (within JUMP_S of each other) AND they span at least SPAN_S of their own time:
a real jump (a stream resuming after an outage, a replay from a later flight, a GPS time fix) goes on ticking and is
followed within its first half second, while a burst of forged or corrupted messages at one instant never is; any
observation near the clock (the genuine stream, at >= 1 Hz) drops the candidate. Times behind the clock are admitted
(the caller keeps the newest of each input) and never move it back.
"""

from __future__ import annotations

from dataclasses import dataclass

NS = 1_000_000_000
JUMP_S = 30.0  # ahead by more than this is a jump to confirm (inputs arrive at >= 1 Hz; a 30 s gap is an outage)
CONFIRM = 3  # consecutive agreeing observations that confirm a jump ...
SPAN_S = 0.5  # ... spanning at least this much of their own source time (a 5 Hz stream: 3-4 messages)


@dataclass
class SourceClock:
    """`admit(t_ns)` says whether a message of source time t_ns may be used; `now_ns` is the clock (0: none yet)."""

    now_ns: int = 0
    jump_s: float = JUMP_S
    confirm: int = CONFIRM
    refused: int = 0  # observations refused as wild (counted for the service's status)
    span_s: float = SPAN_S
    _candidate_ns: int | None = None  # the newest candidate time
    _first_ns: int = 0  # the candidate run's first time
    _agreeing: int = 0

    def admit(self, t_ns: int) -> bool:
        """True when t_ns may be used (and moves the clock forward if it is ahead); False for a wild one."""
        jump_ns = round(self.jump_s * NS)  # integer ns: float64 near 1.7e18 ns is only 256 ns fine
        if self.now_ns == 0 or t_ns <= self.now_ns + jump_ns:
            self._candidate_ns, self._agreeing = None, 0
            self.now_ns = max(self.now_ns, t_ns)
            return True
        if self._candidate_ns is not None and abs(t_ns - self._candidate_ns) <= jump_ns:
            self._agreeing += 1
            self._candidate_ns = max(self._candidate_ns, t_ns)
            self._first_ns = min(self._first_ns, t_ns)
        else:
            self._candidate_ns, self._first_ns, self._agreeing = t_ns, t_ns, 1
        if self._agreeing >= self.confirm and self._candidate_ns - self._first_ns >= round(self.span_s * NS):
            self.now_ns, self._candidate_ns, self._agreeing = self._candidate_ns, None, 0
            return True
        self.refused += 1
        return False

"""Autopilot boot time -> UNIX time, from SYSTEM_TIME.

Entry: `BootClock.update(time_unix_usec, time_boot_ms)` -> `Update`; `to_unix_ns(time_boot_ms)` (None until known).
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

from enum import Enum

MIN_UNIX_US = 1_420_070_400_000_000  # 2015-01-01: an earlier "UNIX time" is an unset clock, not a date
MAX_UNIX_US = 4_102_444_800_000_000  # 2100-01-01 (schemas.messages.T_NS_MAX): later is a corrupt value
STEP_TOLERANCE_S = 1.0  # drift is ms per hour and SYSTEM_TIME jitter ms: a larger step is a jump or a wild value
CONFIRM = 3  # SYSTEM_TIMEs that must agree before the offset jumps (ArduPilot sends ~1 Hz: 3 s)


class Update(Enum):
    """What one SYSTEM_TIME did to the clock."""

    UNSET = "unset"  # no UNIX time in it yet
    BAD = "bad_time"  # a UNIX time past 2100
    OK = "ok"  # taken (the first, or one that agrees with the offset)
    HELD = "held"  # disagrees with the offset: a jump candidate, not (yet) taken
    JUMPED = "jumped"  # CONFIRM agreeing candidates: the offset moved to them


class BootClock:
    """Maps autopilot boot milliseconds to UNIX epoch nanoseconds."""

    def __init__(self, tolerance_s: float = STEP_TOLERANCE_S, confirm: int = CONFIRM) -> None:
        self._offset_us: int | None = None
        self._tolerance_us = int(tolerance_s * 1e6)
        self._confirm = confirm
        self._candidates: list[int] = []  # offsets of consecutive disagreeing SYSTEM_TIMEs that agree together
        self.jumps = 0

    @property
    def known(self) -> bool:
        return self._offset_us is not None

    def update(self, time_unix_usec: int, time_boot_ms: int) -> Update:
        """Take one SYSTEM_TIME (see the module docstring for the rule)."""
        unix_us = int(time_unix_usec)
        if unix_us < MIN_UNIX_US:
            return Update.UNSET
        if unix_us > MAX_UNIX_US:
            return Update.BAD
        offset = unix_us - int(time_boot_ms) * 1000
        current = self._offset_us
        if current is None or abs(offset - current) <= self._tolerance_us:
            self._offset_us = offset
            self._candidates.clear()
            return Update.OK
        cands = self._candidates
        if cands and abs(offset - cands[-1]) > self._tolerance_us:
            cands.clear()
        cands.append(offset)
        if len(cands) < self._confirm:
            return Update.HELD
        self._offset_us = offset
        cands.clear()
        self.jumps += 1
        return Update.JUMPED

    def reset(self) -> None:
        """The autopilot rebooted: its boot time restarted, so the old offset is wrong."""
        self._offset_us = None
        self._candidates.clear()

    def to_unix_ns(self, time_boot_ms: int) -> int | None:
        if self._offset_us is None:
            return None
        return (int(time_boot_ms) * 1000 + self._offset_us) * 1000

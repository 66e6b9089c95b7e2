"""Autopilot boot time -> UNIX time, from SYSTEM_TIME.

GLOBAL_POSITION_INT carries only `time_boot_ms`. SYSTEM_TIME pairs `time_unix_usec` with `time_boot_ms`, so their
difference maps boot time to UNIX time. Autopilots send `time_unix_usec = 0` until they know the time (GPS): such
SYSTEM_TIME messages are ignored. The offset follows the newest SYSTEM_TIME, so the slow drift of the autopilot's
crystal against GPS time (tens of ppm) does not accumulate over a long flight.

Before the first usable SYSTEM_TIME the clock is unknown (`to_unix_ns` returns None): the caller holds the fixes
(see `decoder`) and maps them once the clock is known.
"""

from __future__ import annotations

MIN_UNIX_US = 1_420_070_400_000_000  # 2015-01-01: an earlier "UNIX time" is an unset clock, not a date


class BootClock:
    """Maps autopilot boot milliseconds to UNIX epoch nanoseconds."""

    def __init__(self) -> None:
        self._offset_us: int | None = None

    @property
    def known(self) -> bool:
        return self._offset_us is not None

    def update(self, time_unix_usec: int, time_boot_ms: int) -> bool:
        """Take one SYSTEM_TIME; True when it was usable (a set UNIX time)."""
        if time_unix_usec < MIN_UNIX_US:
            return False
        self._offset_us = int(time_unix_usec) - int(time_boot_ms) * 1000
        return True

    def reset(self) -> None:
        """The autopilot rebooted: its boot time restarted, so the old offset is wrong."""
        self._offset_us = None

    def to_unix_ns(self, time_boot_ms: int) -> int | None:
        if self._offset_us is None:
            return None
        return (int(time_boot_ms) * 1000 + self._offset_us) * 1000

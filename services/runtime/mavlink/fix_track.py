"""The autopilot's GLOBAL_POSITION_INT fixes -> the vehicle's position at a scan's time, no I/O.

The interpolation is ingest's (services/runtime/mavlink/positions.py: linear between the two fixes that bracket the
time, at most MAX_GAP_S apart, the short way across the antimeridian). What the sensor adds: fixes heard out of order
are skipped (ingest rejects them before its track), a fix far behind the newest starts a new timeline (a restarted
simulator or autopilot), and a scan newer than every fix always waits for the next one (`PENDING`), else has a position
or none (`NONE`).
"""

from __future__ import annotations

import enum

from rssiloc.services.runtime.mavlink.positions import MAX_GAP_S, Fix, PositionTrack
from rssiloc.services.runtime.mavlink.positions import Miss as TrackMiss

NEW_TIMELINE_NS = round(MAX_GAP_S * 1e9 * 5)  # a fix this far behind the newest: the source started over

__all__ = ["Fix", "FixTrack", "Miss"]


class Miss(enum.Enum):
    PENDING = "pending"  # newer than the newest fix: ask again after the next
    NONE = "no_position"  # before the fixes kept, in a gap, or too long after the newest fix


class FixTrack:
    """The recent fixes, tolerant of the order a link delivers them in."""

    def __init__(self) -> None:
        self.track = PositionTrack()

    def add(self, fix: Fix) -> None:
        newest = self.track.newest
        if newest is not None and fix.t_ns <= newest.t_ns:
            if fix.t_ns >= newest.t_ns - NEW_TIMELINE_NS:
                return  # a repeat or a late fix: the track already covers it
            self.track = PositionTrack()
        self.track.add(fix)

    def at(self, t_ns: int) -> Fix | Miss:
        newest = self.track.newest
        if newest is None or t_ns > newest.t_ns:  # however late the next fix comes, the scan waits for it
            return Miss.PENDING
        got = self.track.at(t_ns)
        if isinstance(got, Fix):
            return got
        return Miss.PENDING if got is TrackMiss.PENDING else Miss.NONE

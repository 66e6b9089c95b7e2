"""The recent track of a vehicle, and the position at a time between two fixes.

An RSSI scan without a position of its own (the onboard sensor case) gets the position linearly interpolated at its
time between the two GLOBAL_POSITION_INT fixes that bracket it. Over at most MAX_GAP_S (2 s, < 200 m at 100 m/s)
linear interpolation in degrees differs from the geodesic by millimetres; longitude is interpolated along the short
way round, so a track across the antimeridian interpolates correctly.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from enum import Enum

MAX_GAP_S = 2.0  # a longer gap between fixes leaves the position in between unknown (the rule)
KEEP_S = 120.0  # fixes kept for late scans; a scan older than this has no position


@dataclass(frozen=True, slots=True)
class Fix:
    """A validated position fix: t_ns UNIX epoch ns, lat/lon degrees WGS84, altitudes m."""

    t_ns: int
    lat: float
    lon: float
    alt_m: float
    rel_alt_m: float


class Miss(Enum):
    """Why a track has no position at a time."""

    PENDING = "pending"  # after the newest fix, but within MAX_GAP_S of it: a later fix may bracket it
    GAP = "interp_gap"  # the bracketing fixes are more than MAX_GAP_S apart (or none can come within it)
    TOO_OLD = "no_position"  # before the oldest fix kept (or no fix at all yet and never will be)


def interpolate(a: Fix, b: Fix, t_ns: int) -> Fix:
    """The position at t_ns on the straight line from fix a to fix b (a.t_ns <= t_ns <= b.t_ns)."""
    span = b.t_ns - a.t_ns
    w = 0.0 if span == 0 else (t_ns - a.t_ns) / span
    dlon = (b.lon - a.lon + 180.0) % 360.0 - 180.0
    lon = a.lon + w * dlon
    if lon > 180.0:
        lon -= 360.0
    elif lon < -180.0:
        lon += 360.0
    return Fix(t_ns, a.lat + w * (b.lat - a.lat), lon,
               a.alt_m + w * (b.alt_m - a.alt_m), a.rel_alt_m + w * (b.rel_alt_m - a.rel_alt_m))


class PositionTrack:
    """Fixes in strictly increasing time; `at(t_ns)` gives the interpolated position or why there is none."""

    def __init__(self, max_gap_s: float = MAX_GAP_S, keep_s: float = KEEP_S) -> None:
        self.max_gap_ns = int(max_gap_s * 1e9)
        self.keep_ns = int(keep_s * 1e9)
        self._t: list[int] = []
        self._fix: list[Fix] = []

    def __len__(self) -> int:
        return len(self._t)

    @property
    def newest(self) -> Fix | None:
        return self._fix[-1] if self._fix else None

    def add(self, fix: Fix) -> None:
        """Append a fix later than every fix so far (the caller rejects older ones)."""
        if self._t and fix.t_ns <= self._t[-1]:
            raise ValueError("fixes must be added in strictly increasing time")
        self._t.append(fix.t_ns)
        self._fix.append(fix)
        horizon = fix.t_ns - self.keep_ns
        if self._t[0] < horizon and len(self._t) > 64:  # trim in batches: list deletion at the head is O(n)
            k = bisect.bisect_left(self._t, horizon)
            del self._t[:k]
            del self._fix[:k]

    def first_at_or_after(self, t_ns: int) -> int | None:
        """The time (ns) of the first fix kept at or after t_ns; None: none yet."""
        k = bisect.bisect_left(self._t, t_ns)
        return self._t[k] if k < len(self._t) else None

    def at(self, t_ns: int) -> Fix | Miss:
        if not self._t:
            return Miss.PENDING
        if t_ns > self._t[-1]:
            return Miss.PENDING if t_ns - self._t[-1] <= self.max_gap_ns else Miss.GAP
        k = bisect.bisect_left(self._t, t_ns)
        if self._t[k] == t_ns:
            return self._fix[k]
        if k == 0:
            return Miss.TOO_OLD
        a, b = self._fix[k - 1], self._fix[k]
        if b.t_ns - a.t_ns > self.max_gap_ns:
            return Miss.GAP
        return interpolate(a, b, t_ns)

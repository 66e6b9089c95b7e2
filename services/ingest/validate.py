"""What ingest refuses to publish, and why: each check returns None (fine) or a rejection reason.

Entry: `check_rssi`, `check_position`, `check_time`, `TimeGuard` (one per stream), `JumpGuard`.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import math
from collections import deque

from rssiloc.schemas.messages import T_NS_MAX
from rssiloc.services.ingest.clock import MIN_UNIX_US
from rssiloc.services.runtime.geo.frame import haversine_m

RSSI_MIN_DBM = -130.0  # below any receiver's sensitivity: a sensor fault, not a reading
RSSI_MAX_DBM = 0.0  # 1 mW into the receiver at the paper's distances means a fault or the transmitter on board
POLAR_LAT_DEG = 89.9  # within 11 km of a pole: no UAV survey flies there, and a local frame there degenerates
NULL_ISLAND_DEG = 0.01  # autopilots send 0/0 before their first fix, and an EKF without origin drifts metres from it
ALT_MIN_M = -1000.0  # the message schema's altitude range
ALT_MAX_M = 20000.0
MAX_SPEED_MPS = 100.0  # faster than any small UAV: a position that implies more is a glitch
REANCHOR_AFTER = 3  # this many consecutive jumps that agree with each other are a real relocation, not a glitch
RECENT_TIMES = 512  # timestamps remembered to tell a late duplicate from time going backwards
MIN_T_NS = MIN_UNIX_US * 1000  # 2015-01-01: an earlier time is an unset clock, not a date
TIME_AHEAD_S = 30.0  # longer than a telemetry radio's fades at range; a clock error that matters is >= hours
TIME_BACK_S = 10.0  # further back than a log's repeated frames (ArduPilot repeats ~1.2 s) or a UDP reordering
TIME_CONFIRM = 3  # as REANCHOR_AFTER: 3 s of 1 Hz scans, 0.75 s of 4 Hz fixes


def check_rssi(rssi_dbm: float) -> str | None:
    if not math.isfinite(rssi_dbm):
        return "nan"
    if not RSSI_MIN_DBM <= rssi_dbm <= RSSI_MAX_DBM:
        return "rssi_range"
    return None


def check_position(lat: float, lon: float, alt_m: float, rel_alt_m: float) -> str | None:
    """lat/lon degrees WGS84, altitudes m."""
    if not all(math.isfinite(v) for v in (lat, lon, alt_m, rel_alt_m)):
        return "nan"
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return "lat_lon_range"
    if abs(lat) > POLAR_LAT_DEG:
        return "polar"
    if abs(lat) < NULL_ISLAND_DEG and abs(lon) < NULL_ISLAND_DEG:
        return "null_island"
    if not (ALT_MIN_M <= alt_m <= ALT_MAX_M and ALT_MIN_M <= rel_alt_m <= ALT_MAX_M):
        return "alt_range"
    return None


def check_time(t_ns: int) -> str | None:
    """`bad_time` outside [2015-01-01, 2100-01-01] (UNIX epoch ns), which also keeps every t_ns inside int64."""
    return None if MIN_T_NS <= t_ns <= T_NS_MAX else "bad_time"


class TimeGuard:
    """The time rule of one stream (see the module docstring): `check(t)` then, when the caller takes the reading,
    `accept(t)`, which returns True when it starts a new timeline (the caller then drops state of the old one)."""

    def __init__(self, ahead_s: float = TIME_AHEAD_S, back_s: float = TIME_BACK_S,
                 confirm: int = TIME_CONFIRM) -> None:
        self.ahead_ns = int(ahead_s * 1e9)
        self.back_ns = int(back_s * 1e9)
        self.confirm = confirm
        self._last: int | None = None
        self._recent: deque[int] = deque(maxlen=RECENT_TIMES)
        self._recent_set: set[int] = set()
        self._streak: list[int] = []  # consecutive jump candidates that agree with each other
        self._jump = False  # the time just checked confirms a jump
        self.jumps = 0

    def check(self, t: int) -> str | None:
        self._jump = False
        if not MIN_T_NS <= t <= T_NS_MAX:
            return "bad_time"  # never a candidate: no clock jumps to 1970 or past 2100
        last = self._last
        if last is None:
            return None
        if t in self._recent_set:
            return "duplicate"
        ahead = t > last + self.ahead_ns
        if ahead or t < last - self.back_ns:
            streak = self._streak
            if not (streak and 0 < t - streak[-1] <= self.ahead_ns):
                streak.clear()
            streak.append(t)
            if len(streak) >= self.confirm:
                self._jump = True
                return None
            return "time_ahead" if ahead else "time_backwards"
        self._streak.clear()
        return "time_backwards" if t < last else None

    def accept(self, t: int) -> bool:
        jumped = self._jump
        if jumped:
            self._jump = False
            self._streak.clear()
            self._recent.clear()
            self._recent_set.clear()
            self.jumps += 1
        if len(self._recent) == self._recent.maxlen:
            self._recent_set.discard(self._recent[0])
        self._recent.append(t)
        self._recent_set.add(t)
        self._last = t
        return jumped


def _speed_mps(a: tuple[int, float, float], b: tuple[int, float, float]) -> float:
    """Ground speed between (t_ns, lat, lon) points; infinite for equal times at different places."""
    dist = float(haversine_m(a[1], a[2], b[1], b[2]))
    dt = abs(b[0] - a[0]) * 1e-9
    if dt == 0.0:
        return 0.0 if dist == 0.0 else math.inf
    return dist / dt


class JumpGuard:
    """Rejects a position that implies more than MAX_SPEED_MPS from the last accepted one.

    A lone glitch is rejected; REANCHOR_AFTER consecutive rejected points that agree with each other (the vehicle
    really is elsewhere, e.g. the first accepted point was the glitch) become the new reference.
    """

    def __init__(self, max_speed_mps: float = MAX_SPEED_MPS) -> None:
        self.max_speed = max_speed_mps
        self._ref: tuple[int, float, float] | None = None
        self._streak: list[tuple[int, float, float]] = []
        self.reanchors = 0

    def check(self, t_ns: int, lat: float, lon: float) -> str | None:
        """None (and the point becomes the reference) or `position_jump`."""
        point = (t_ns, lat, lon)
        if self._ref is None or _speed_mps(self._ref, point) <= self.max_speed:
            self._ref = point
            self._streak.clear()
            return None
        if self._streak and _speed_mps(self._streak[-1], point) > self.max_speed:
            self._streak.clear()
        self._streak.append(point)
        if len(self._streak) >= REANCHOR_AFTER:
            self._ref = point
            self._streak.clear()
            self.reanchors += 1
            return None
        return "position_jump"

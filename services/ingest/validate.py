"""What ingest refuses to publish, and why: each check returns None (fine) or a rejection reason.

Reasons (counted as `rejected_<reason>`): `nan`, `rssi_range`, `lat_lon_range`, `null_island`, `alt_range`,
`position_jump`, `time_backwards`, `duplicate`.
"""

from __future__ import annotations

import math
from collections import deque

from services.runtime.geo import haversine_m

RSSI_MIN_DBM = -130.0  # below any receiver's sensitivity: a sensor fault, not a reading
RSSI_MAX_DBM = 0.0  # 1 mW into the receiver at the paper's distances means a fault or the transmitter on board
NULL_ISLAND_DEG = 0.01  # autopilots send 0/0 before their first fix, and an EKF without origin drifts metres from it
ALT_MIN_M = -1000.0  # the message schema's altitude range
ALT_MAX_M = 20000.0
MAX_SPEED_MPS = 100.0  # faster than any small UAV: a position that implies more is a glitch
REANCHOR_AFTER = 3  # this many consecutive jumps that agree with each other are a real relocation, not a glitch
RECENT_TIMES = 512  # timestamps remembered to tell a late duplicate from time going backwards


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
    if abs(lat) < NULL_ISLAND_DEG and abs(lon) < NULL_ISLAND_DEG:
        return "null_island"
    if not (ALT_MIN_M <= alt_m <= ALT_MAX_M and ALT_MIN_M <= rel_alt_m <= ALT_MAX_M):
        return "alt_range"
    return None


class TimeGuard:
    """Source timestamps of one stream must grow; a repeat of a recent one is a duplicate."""

    def __init__(self) -> None:
        self._last: int | None = None
        self._recent: deque[int] = deque(maxlen=RECENT_TIMES)
        self._recent_set: set[int] = set()

    def check(self, t: int) -> str | None:
        if t in self._recent_set:
            return "duplicate"
        if self._last is not None and t < self._last:
            return "time_backwards"
        return None

    def accept(self, t: int) -> None:
        if len(self._recent) == self._recent.maxlen:
            self._recent_set.discard(self._recent[0])
        self._recent.append(t)
        self._recent_set.add(t)
        self._last = t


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

"""The autopilot's ATTITUDE frames -> the aircraft's roll, pitch and yaw at a scan's time (degrees, as ingest
attaches them to each RssiSample for the estimator's antenna model), no I/O. Linear interpolation between the two
frames that bracket the time when they are at most MAX_GAP_S apart (yaw the short way round); None otherwise."""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass, field

MAX_GAP_S = 0.5  # ingest's rule: ArduPilot streams ATTITUDE at 4-10 Hz; a wider gap says nothing about the turn
KEEP = 256  # frames kept: > 25 s at 10 Hz, longer than any scan waits for its fix
DECIMALS = 1  # degrees, as ingest rounds them


@dataclass(frozen=True)
class Attitude:
    t_ns: int
    roll_deg: float
    pitch_deg: float
    yaw_deg: float


@dataclass
class AttitudeTrack:
    frames: deque[Attitude] = field(default_factory=lambda: deque(maxlen=KEEP))

    def add(self, t_ns: int, roll_rad: float, pitch_rad: float, yaw_rad: float) -> bool:
        """One ATTITUDE (radians); False (dropped) when not finite, out of range or not newer than the last."""
        if not all(math.isfinite(v) for v in (roll_rad, pitch_rad, yaw_rad)):
            return False
        if abs(roll_rad) > math.pi or abs(pitch_rad) > math.pi / 2 or abs(yaw_rad) > 2 * math.pi:
            return False
        if self.frames and t_ns <= self.frames[-1].t_ns:
            if t_ns < self.frames[-1].t_ns - 10**10:  # 10 s back: a new timeline
                self.frames.clear()
            else:
                return False
        yaw = (math.degrees(yaw_rad) + 180.0) % 360.0 - 180.0
        self.frames.append(Attitude(t_ns, math.degrees(roll_rad), math.degrees(pitch_rad), yaw))
        return True

    def at(self, t_ns: int) -> tuple[float, float, float] | None:
        """(roll, pitch, yaw) degrees at `t_ns`, rounded to 0.1, or None."""
        if not self.frames or not self.frames[0].t_ns <= t_ns <= self.frames[-1].t_ns:
            return None
        times = [a.t_ns for a in self.frames]
        i = bisect.bisect_left(times, t_ns)
        b = self.frames[i]
        if b.t_ns == t_ns:
            return _rounded(b.roll_deg, b.pitch_deg, b.yaw_deg)
        a = self.frames[i - 1]
        if (b.t_ns - a.t_ns) / 1e9 > MAX_GAP_S:
            return None
        u = (t_ns - a.t_ns) / (b.t_ns - a.t_ns)
        dyaw = (b.yaw_deg - a.yaw_deg + 180.0) % 360.0 - 180.0
        yaw = (a.yaw_deg + u * dyaw + 180.0) % 360.0 - 180.0
        return _rounded(a.roll_deg + u * (b.roll_deg - a.roll_deg), a.pitch_deg + u * (b.pitch_deg - a.pitch_deg), yaw)


def _rounded(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    return (round(min(180.0, max(-180.0, roll)), DECIMALS), round(min(90.0, max(-90.0, pitch)), DECIMALS),
            round(min(180.0, max(-180.0, yaw)), DECIMALS))

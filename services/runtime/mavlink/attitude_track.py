"""A vehicle's recent attitude (MAVLink ATTITUDE) and the attitude at a scan's time: the one rule that ingest (for
each RssiSample) and a companion (the sensor, the simulator's radio world) both follow, no I/O.

ArduPilot streams ATTITUDE at 4-10 Hz, so a scan's attitude is interpolated between the two frames that bracket it
when they are at most MAX_GAP_S apart (yaw the short way round), or held from the newest when the scan is at most
`hold_s` after it. Otherwise there is none (None): not an error, the estimator then falls back to the
elevation-only pattern. Radians here; `wire_degrees` gives the RssiSample's degrees."""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

MAX_GAP_S = 0.5  # bracketing frames further apart than this: a roll rate of 30 deg/s makes 15 deg of error
HOLD_S = 0.25  # ingest: a scan this soon after the newest ATTITUDE takes it as it is (a scan with its own position
# is published as it arrives, before the next ATTITUDE)
KEEP_S = 120.0  # as positions.KEEP_S: late scans are placed at most this far back
DECIMALS = 1  # degrees on the wire: far finer than an airframe's antenna pattern is known, and each sample
# crosses the radio: full float precision would add ~40 bytes (+30%) to every RssiSample's JSON


@dataclass(frozen=True, slots=True)
class Attitude:
    """t_ns UNIX epoch ns; roll, pitch, yaw radians (ZYX Euler, yaw from north)."""

    t_ns: int
    roll: float
    pitch: float
    yaw: float


def valid(roll: float, pitch: float, yaw: float) -> bool:
    """Finite, |roll| <= pi, |pitch| <= pi/2, |yaw| <= 2 pi (ArduPilot sends -pi..pi; some stacks 0..2 pi)."""
    return (all(math.isfinite(v) for v in (roll, pitch, yaw)) and abs(roll) <= math.pi + 1e-6
            and abs(pitch) <= math.pi / 2 + 1e-6 and abs(yaw) <= 2 * math.pi + 1e-6)


def wire_degrees(att: Attitude) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in degrees rounded to DECIMALS, as RssiSample carries them."""
    return (round(math.degrees(att.roll), DECIMALS), round(math.degrees(att.pitch), DECIMALS),
            round(math.degrees(att.yaw), DECIMALS))


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class AttitudeTrack:
    """Attitudes in strictly increasing time (an older or repeated time is ignored: ATTITUDE is advisory)."""

    def __init__(self, max_gap_s: float = MAX_GAP_S, hold_s: float = HOLD_S, keep_s: float = KEEP_S) -> None:
        self.max_gap_ns = int(max_gap_s * 1e9)
        self.hold_ns = int(hold_s * 1e9)
        self.keep_ns = int(keep_s * 1e9)
        self._t: list[int] = []
        self._a: list[Attitude] = []

    def __len__(self) -> int:
        return len(self._t)

    @property
    def newest_ns(self) -> int | None:
        return self._t[-1] if self._t else None

    def add(self, att: Attitude) -> bool:
        """Append; False (and nothing kept) when it is not newer than the newest."""
        if self._t and att.t_ns <= self._t[-1]:
            return False
        self._t.append(att.t_ns)
        self._a.append(att)
        horizon = att.t_ns - self.keep_ns
        if self._t[0] < horizon and len(self._t) > 256:  # trim in batches
            k = bisect.bisect_left(self._t, horizon)
            del self._t[:k]
            del self._a[:k]
        return True

    def at(self, t_ns: int) -> Attitude | None:
        if not self._t:
            return None
        if t_ns >= self._t[-1]:
            newest = self._a[-1]
            return newest if t_ns - newest.t_ns <= self.hold_ns else None
        k = bisect.bisect_left(self._t, t_ns)
        if self._t[k] == t_ns:
            return self._a[k]
        if k == 0:
            return None
        a, b = self._a[k - 1], self._a[k]
        if b.t_ns - a.t_ns > self.max_gap_ns:
            return None
        w = (t_ns - a.t_ns) / (b.t_ns - a.t_ns)
        return Attitude(t_ns, a.roll + w * (b.roll - a.roll), a.pitch + w * (b.pitch - a.pitch),
                        _wrap(a.yaw + w * _wrap(b.yaw - a.yaw)))

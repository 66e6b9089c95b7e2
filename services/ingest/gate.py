"""The command gate: ingest's own check of every GuidanceCommand against the flight envelope, whatever the planner
says (no I/O, no clock of its own: the caller passes the vehicle's source time and its newest fix). Its checks, in
order, are docs/ARCHITECTURE.md's "Ingest's command gate".
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

from rssiloc.schemas.messages import GuidanceCommand
from rssiloc.services.runtime.airframes import FIXED_WING, MULTIROTOR, AirframeLimits
from rssiloc.services.runtime.fleet import command_auth
from rssiloc.services.runtime.geo.fence import Fence

NS = 1_000_000_000
FLOAT32_MAX = 3.4028234663852886e38
DEFAULT_RATE_HZ = 2.0  # the planner's fastest: --min-command-interval-s 0.5
DEFAULT_BURST = 5  # a planner re-sending after a refusal, or a restarted one, is not held back
MAX_FIX_AGE_S = 5.0  # as the command's max age: 5 s at 20 m/s is 100 m from where the fix says
MAX_SOURCES = 256  # (vehicle, source) sequence counters kept
REASONS = ("unsigned", "bad_auth", "not_finite", "replay", "rate", "altitude", "speed", "loiter", "no_position",
           "position_stale", "outside_fence", "path", "loiter_circle")


@dataclass(frozen=True, slots=True)
class Envelope:
    """Where commands may send the aircraft: the fence (and its no-go zones), the altitude band (m above home) and
    the airframe's limits (None: chosen by the autopilot's MAV_TYPE)."""

    fence: Fence
    alt_min_m: float
    alt_max_m: float
    airframe: AirframeLimits | None = None


@dataclass(frozen=True, slots=True)
class Refusal:
    reason: str  # counted as commands_refused_<reason>, the ack's detail starts with it
    detail: str


@dataclass(slots=True)
class _Bucket:
    tokens: float
    t_ns: int


class Gate:
    """The envelope check of one ingest (module docstring). `rate_hz` commands per second of source time, `burst`;
    `key` the 32-byte command key (None: unsigned commands are taken, `--insecure-commands`)."""

    def __init__(self, envelope: Envelope, rate_hz: float = DEFAULT_RATE_HZ, burst: int = DEFAULT_BURST,
                 max_fix_age_s: float = MAX_FIX_AGE_S, key: bytes | None = None) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0 and burst >= 1):
            raise ValueError(f"rate {rate_hz} Hz, burst {burst}: need a finite rate > 0 and a burst >= 1")
        self.envelope = envelope
        self.key = key
        self.rate_hz = rate_hz
        self.burst = burst
        self.max_fix_age_ns = int(max_fix_age_s * NS)
        self._seq: OrderedDict[tuple[str, str | None], int] = OrderedDict()
        self._buckets: OrderedDict[str, _Bucket] = OrderedDict()

    def airframe(self, fixed_wing: bool) -> AirframeLimits:
        if self.envelope.airframe is not None:
            return self.envelope.airframe
        return FIXED_WING if fixed_wing else MULTIROTOR

    # -- on receipt ---------------------------------------------------------------------------------------------
    def admit(self, cmd: GuidanceCommand, now_ns: int | None) -> Refusal | None:
        """Tag, numbers, sequence, rate (module docstring); `now_ns` the vehicle's source time (None: not known yet,
        the rate is not charged: the command is refused `no_clock` after this). A command admitted uses its sequence
        number and a token, whatever happens to it later; one refused here uses neither."""
        if self.key is not None:
            if cmd.auth is None:
                return Refusal("unsigned", "no authenticator: only the planner with the command key may command")
            if not command_auth.verify(cmd, self.key):
                return Refusal("bad_auth", "the authenticator does not verify under ingest's command key")
        bad = _not_finite(cmd)
        if bad is not None:
            return Refusal("not_finite", f"{bad} is not a finite float32")
        who = (cmd.vehicle, cmd.source)
        last = self._seq.get(who)
        if last is not None and cmd.seq <= last:
            return Refusal("replay", f"seq {cmd.seq} not above the last admitted {last} of this source")
        if now_ns is not None and not self._take(cmd.vehicle, now_ns):
            return Refusal("rate", f"more than {self.rate_hz:g} commands per second of source time "
                                   f"(burst {self.burst})")
        self._seq[who] = cmd.seq
        self._seq.move_to_end(who)
        if len(self._seq) > MAX_SOURCES:
            self._seq.popitem(last=False)
        return None

    def _take(self, vid: str, now_ns: int) -> bool:
        b = self._buckets.get(vid)
        if b is None:
            b = self._buckets[vid] = _Bucket(float(self.burst), now_ns)
            if len(self._buckets) > MAX_SOURCES:
                self._buckets.popitem(last=False)
        self._buckets.move_to_end(vid)
        # a source clock that went back (a new timeline) refills nothing, and the bucket refills from there on: a
        # wild timestamp never freezes the gate
        b.tokens = min(float(self.burst), b.tokens + max(0, now_ns - b.t_ns) / NS * self.rate_hz)
        b.t_ns = now_ns
        if b.tokens < 1.0:
            return False
        b.tokens -= 1.0
        return True

    # -- before sending -----------------------------------------------------------------------------------------
    def check(self, cmd: GuidanceCommand, here: tuple[int, float, float] | None, now_ns: int,
              fixed_wing: bool) -> Refusal | None:
        """The envelope (module docstring): `here` the vehicle's newest fix (t_ns, lat, lon degrees) or None,
        `now_ns` its source time."""
        env = self.envelope
        af = self.airframe(fixed_wing)
        if not env.alt_min_m <= cmd.rel_alt_m <= env.alt_max_m:
            return Refusal("altitude", f"{cmd.rel_alt_m:g} m above home is outside the band "
                                       f"{env.alt_min_m:g}-{env.alt_max_m:g} m")
        if cmd.speed_mps is not None and not af.min_speed_mps <= cmd.speed_mps <= af.max_speed_mps:
            return Refusal("speed", f"{cmd.speed_mps:g} m/s is outside the {af.name}'s "
                                    f"{af.min_speed_mps:g}-{af.max_speed_mps:g} m/s")
        radius = cmd.loiter_radius_m if cmd.loiter_radius_m > 0 else af.loiter_radius_m
        if af.min_turn_radius_m > 0 and radius < af.min_turn_radius_m:
            return Refusal("loiter", f"loiter radius {radius:g} m is tighter than the {af.name}'s "
                                     f"{af.min_turn_radius_m:.0f} m turn")
        if here is None:
            return Refusal("no_position", f"no fix of {cmd.vehicle} yet: the path cannot be checked")
        fix_ns, lat, lon = here
        if now_ns - fix_ns > self.max_fix_age_ns:
            return Refusal("position_stale", f"the newest fix is {(now_ns - fix_ns) / NS:.1f} s old")
        fence = env.fence
        xy = fence.to_local([cmd.lat, lat], [cmd.lon, lon])  # one projection for both points: most of the cost
        target, start = xy[:1], xy[1:]
        if not fence.segments_inside_xy(start, target)[0]:  # both ends inside, and nothing in between: one test
            if not fence.points_inside_xy(target)[0]:
                return Refusal("outside_fence", f"target {cmd.lat:.7f}, {cmd.lon:.7f} is outside the fence or "
                                                "inside a no-go zone")
            return Refusal("path", f"the straight path from {lat:.7f}, {lon:.7f} to the target leaves the fence")
        if radius > 0 and not fence.circles_inside_xy(target, radius)[0]:
            return Refusal("loiter_circle", f"the {radius:g} m loiter circle about the target leaves the fence")
        return None


def _not_finite(cmd: GuidanceCommand) -> str | None:
    for name in ("lat", "lon", "rel_alt_m", "loiter_radius_m", "speed_mps"):
        v = getattr(cmd, name)
        if v is not None and not (math.isfinite(v) and abs(v) <= FLOAT32_MAX):
            return f"{name} {v!r}"
    return None

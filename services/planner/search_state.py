"""What the search strategy sees and what it answers: the contract between the planner service and strategy.py.

`strategy.choose(state: SearchState, now_ns: int) -> Decision` is a pure function: it reads the snapshot below
(immutable; arrays are read-only views) and returns the next waypoints. Everything around it (freshness, the
geofence and altitude gate, the GUIDED gate, the command interval, found/done) is the planner's, not the strategy's:
a Decision is a proposal, and the safety gate (safety.py) refuses any path that leaves the fence or the band.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from rssiloc.schemas.messages import Calibration, Estimate, VehiclePosition, Waypoint

if TYPE_CHECKING:
    from rssiloc.services.planner.fence import Fence

IntArray = npt.NDArray[np.int64]
Array = npt.NDArray[np.float64]
G_MPS2 = 9.80665


@dataclass(frozen=True)
class AirframeLimits:
    """The aircraft's limits the planner plans within (SI units).

    name              "multirotor" or "fixed-wing"
    cruise_mps        the speed the search is flown at, m/s (ground speed asked in commands when not None)
    min_speed_mps     slowest forward flight (0 for a multirotor: it hovers)
    max_speed_mps     fastest
    min_turn_radius_m tightest turn at cruise (0 for a multirotor: it turns on the spot)
    loiter_radius_m   the circle a fixed-wing flies about a reached point (0: a multirotor hovers there)
    fence_margin_m    how far inside the fence (and outside its holes) every checked path and circle must stay:
                      GPS error plus the overshoot of the autopilot's guidance
    brake_mps2        a multirotor's braking deceleration, m/s^2 (0: not modelled; a fixed-wing never stops): with
    response_s        its velocity loop's lag, s, where a turn carries the aircraft before it follows a new target:
                      the stopping point, v * response_s + v^2 / (2 brake_mps2) ahead (safety.stopping_point_xy)
    """

    name: str
    cruise_mps: float
    min_speed_mps: float
    max_speed_mps: float
    min_turn_radius_m: float
    loiter_radius_m: float
    fence_margin_m: float
    brake_mps2: float = 0.0
    response_s: float = 0.0

    @property
    def hovers(self) -> bool:
        return self.loiter_radius_m == 0.0


def _turn_radius_m(speed_mps: float, bank_deg: float) -> float:
    return speed_mps**2 / (G_MPS2 * math.tan(math.radians(bank_deg)))


# the simulator's multirotor (1-20 m/s, hover); 8 m/s: a survey speed RSSI at 1 Hz samples every 8 m. Braking: 0.8 of
# ArduCopter's default WPNAV_ACCEL (2.5 m/s^2; the rest turns it), a 1 s response (its velocity loop and the link)
MULTIROTOR = AirframeLimits("multirotor", cruise_mps=8.0, min_speed_mps=0.0, max_speed_mps=20.0,
                            min_turn_radius_m=0.0, loiter_radius_m=0.0, fence_margin_m=5.0, brake_mps2=2.0,
                            response_s=1.0)
# the simulator's fixed-wing (services/simulator/flight.py: 15-25 m/s, cruise 20, bank 35 deg -> 58 m at cruise);
# ArduPlane's WP_LOITER_RAD default is 60 m; the margin covers the L1 controller's overshoot onto a circle
FIXED_WING = AirframeLimits("fixed-wing", cruise_mps=20.0, min_speed_mps=15.0, max_speed_mps=25.0,
                            min_turn_radius_m=_turn_radius_m(20.0, 35.0), loiter_radius_m=60.0, fence_margin_m=20.0)
AIRFRAMES: dict[str, AirframeLimits] = {a.name: a for a in (MULTIROTOR, FIXED_WING)}


@dataclass(frozen=True)
class SampleTrack:
    """Every RSSI sample of one channel so far, in arrival order, as (N,) arrays: t_ns (UNIX ns, source time),
    lat, lon (degrees), alt_m (MSL), rel_alt_m (above home), rssi_dbm."""

    t_ns: IntArray
    lat: Array
    lon: Array
    alt_m: Array
    rel_alt_m: Array
    rssi_dbm: Array

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    @classmethod
    def empty(cls) -> SampleTrack:
        z = np.zeros(0)
        return cls(np.zeros(0, dtype=np.int64), z, z, z, z, z)


@dataclass(frozen=True)
class ChannelView:
    """One channel: its newest ml Estimate (with cov_ee/en/nn_m2 and radius95_m; None before the first), its newest
    Calibration (None when none was published: ml calibrates itself) and its samples."""

    channel: int
    estimate: Estimate | None
    calibration: Calibration | None
    samples: SampleTrack


@dataclass(frozen=True)
class SearchState:
    """The planner's snapshot at one planning step (source time `now_ns`).

    vehicle        the vehicle id
    position       the newest fix (lat, lon, alt_m, rel_alt_m, vn/ve/vd_mps, heading)
    channels       channel -> ChannelView, every channel heard so far (found ones included)
    found          channels already marked found: the strategy searches the others
    airframe       the limits to plan within
    fence          the geofence (fence.Fence: contains_path / contains_circle on (lat, lon) points, its local frame)
    alt_m          the altitude to fly at, m above home (--alt-m)
    alt_min_m, alt_max_m  the altitude band every waypoint must be in, m above home
    time_left_s    what is left of the time budget, s of source time
    found_radius_m a channel is found when its 95% radius is at most this, m
    refine         every channel is found and time is left (--after-found refine): go on shrinking the found
                   channels' regions (to REFINE_FRACTION of the found radius) instead of handing back
    """

    vehicle: str
    position: VehiclePosition
    channels: Mapping[int, ChannelView]
    found: frozenset[int]
    airframe: AirframeLimits
    fence: Fence
    alt_m: float
    alt_min_m: float
    alt_max_m: float
    time_left_s: float
    found_radius_m: float
    refine: bool = False


@dataclass(frozen=True)
class Decision:
    """The strategy's answer: the waypoints to fly next (the first is commanded now), the channel they search (None:
    none, e.g. exploring before any estimate), the 95% radius expected after them (m), the expected information gain
    (nats, log det), why (one line, for the plan's reason) and the ground speed to ask for (None: the airframe's
    cruise)."""

    waypoints: list[Waypoint]
    channel: int | None
    predicted_radius95_m: float | None = None
    information_gain: float | None = None
    reason: str = ""
    speed_mps: float | None = None
    extra: dict[str, float] = field(default_factory=dict)

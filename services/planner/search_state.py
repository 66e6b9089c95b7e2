"""What the search strategy sees and what it answers: the contract between the planner service and strategy.py.

`strategy.choose(state: SearchState, now_ns: int) -> Decision` is a pure function: it reads the snapshot below
(immutable; arrays are read-only views) and returns the next waypoints. Everything around it (freshness, the
geofence and altitude gate, the GUIDED gate, the command interval, found/done) is the planner's, not the strategy's:
a Decision is a proposal, and the safety gate (safety.py) refuses any path that leaves the fence or the band.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from rssiloc.schemas.messages import Calibration, Estimate, VehiclePosition, Waypoint
from rssiloc.services.runtime.airframes import AirframeLimits

if TYPE_CHECKING:
    from rssiloc.services.runtime.geo.fence import Fence

IntArray = npt.NDArray[np.int64]
Array = npt.NDArray[np.float64]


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
    wind_en        the wind (east, north) m/s a fixed-wing's tracks are predicted in (wind.py; still air: 0, 0)
    commanded      the point the autopilot was last commanded to and accepted, while it is in GUIDED (None: none, or
                   advisory): a strategy may keep to it (strategy.COMMIT_MARGIN)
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
    wind_en: tuple[float, float] = (0.0, 0.0)
    commanded: Waypoint | None = None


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

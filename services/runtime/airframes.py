"""The airframes' limits the planner plans within and ingest's command gate enforces (SI units): one table for both
services, so the envelope the planner checks is the one ingest checks again."""

from __future__ import annotations

import math
from dataclasses import dataclass

G_MPS2 = 9.80665
# ArduCopter flies a GUIDED go-to with WPNav at WPNAV_SPEED (this is its default); the DO_CHANGE_SPEED sent before it
# raises the position controller's limit, not WPNav's: on SITL, asked 12 m/s, it flew 10.0 at the 90th percentile
# (bench/model_gap.py, docs/planner.md)
ARDUCOPTER_WPNAV_SPEED_MPS = 10.0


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
                      a multirotor's stopping point, v * response_s + v^2 / (2 brake_mps2) ahead
                      (safety.stopping_point_xy); a fixed-wing flies on this long before it turns (candidates.FixedWing)
    guided_max_mps    the fastest the autopilot flies a guided go-to whatever speed is asked (None: as asked)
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
    guided_max_mps: float | None = None

    @property
    def hovers(self) -> bool:
        return self.loiter_radius_m == 0.0


def _turn_radius_m(speed_mps: float, bank_deg: float) -> float:
    return speed_mps**2 / (G_MPS2 * math.tan(math.radians(bank_deg)))


# the simulator's multirotor (1-20 m/s, hover); 8 m/s: a survey speed RSSI at 1 Hz samples every 8 m. Braking: 0.8 of
# ArduCopter's default WPNAV_ACCEL (2.5 m/s^2; the rest turns it), a 1 s response (its velocity loop and the link)
MULTIROTOR = AirframeLimits("multirotor", cruise_mps=8.0, min_speed_mps=0.0, max_speed_mps=20.0,
                            min_turn_radius_m=0.0, loiter_radius_m=0.0, fence_margin_m=5.0, brake_mps2=2.0,
                            response_s=1.0, guided_max_mps=ARDUCOPTER_WPNAV_SPEED_MPS)
# the simulator's fixed-wing (services/simulator/flight.py: 15-25 m/s, cruise 20, bank 35 deg -> 58 m at cruise);
# ArduPlane's WP_LOITER_RAD default is 60 m; the margin covers the L1 controller's overshoot onto a circle. Its
# response: a roll reversal, 35 deg one way to 35 deg the other at the simulator's 60 deg/s, 1.17 s (ArduPlane's roll
# time constant RLL2SRV_TCONST is 0.5 s), in which it flies on about straight (gtu-sim mixed seed 20: the turn the
# model began at once began 27 m later, 12 m past the edge)
FIXED_WING = AirframeLimits("fixed-wing", cruise_mps=20.0, min_speed_mps=15.0, max_speed_mps=25.0,
                            min_turn_radius_m=_turn_radius_m(20.0, 35.0), loiter_radius_m=60.0, fence_margin_m=20.0,
                            response_s=2.0 * 35.0 / 60.0)
AIRFRAMES: dict[str, AirframeLimits] = {a.name: a for a in (MULTIROTOR, FIXED_WING)}

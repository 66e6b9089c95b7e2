"""A multirotor: limits, its guidance per leg and its point-mass dynamics, advanced one physics step at a time.

A multirotor flies to a point and stops there: the ground velocity is steered straight at the leg's point with a
speed that falls as sqrt(2 a d) near it (so it brakes to a stop), first-order lag and an acceleration limit; it
climbs and sinks at ArduCopter's default rates, yaws toward where it flies (WP_YAW_BEHAVIOR "face next waypoint")
at a yaw-rate limit, so a lawnmower's corner is a stop and a turn in place; wind and gusts only tilt it (its
position controller holds the ground track). Roll and pitch are the tilt that makes the horizontal acceleration
plus the air drag (the antenna pattern sees them). Modes inside the simulator are ArduPlane's numbers
(guidance.MODE_*); `modes.py` reports them as ArduCopter's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from rssiloc.services.runtime.airframes import ARDUCOPTER_WPNAV_SPEED_MPS
from rssiloc.services.simulator.flight import Stepping, StepRecord, Wind, _Pilot
from rssiloc.services.simulator.guidance import (
    MODE_AUTO,
    MODE_GUIDED,
    MODE_LOITER,
    MODE_TAKEOFF,
    G,
    Guidance,
    LegMemory,
    Situation,
    Target,
    alt_band,
    loiter,
    wrap,
)
from rssiloc.services.simulator.plan import Guided, Hover, Land, Leg, Loiter, Plan, Takeoff, Waypoint

ARRIVE_M = 2.0  # ArduCopter's WPNAV_RADIUS default: a waypoint is reached within 2 m


@dataclass(frozen=True)
class Multirotor:
    """Limits of a multirotor (SI units): speeds, the altitude band above home a guided target is clamped into,
    accelerations, climb and sink rates (ArduCopter's WPNAV defaults), tilt and yaw-rate limits, air drag."""

    kind: str = "multirotor"
    v_min: float = 1.0  # m/s: the slowest commanded speed (it hovers at 0 regardless)
    v_max: float = 20.0
    v_cruise: float = ARDUCOPTER_WPNAV_SPEED_MPS  # WPNAV_SPEED: AUTO's legs, and the fastest GUIDED go-to
    v_approach: float = 5.0
    alt_min_m: float = 20.0
    alt_max_m: float = 100.0
    accel_max: float = 2.5  # m/s^2 horizontal
    climb_max: float = 2.5  # m/s (WPNAV_SPEED_UP)
    sink_max: float = 1.5  # m/s (WPNAV_SPEED_DN)
    tilt_max_deg: float = 30.0
    yaw_rate_deg: float = 90.0  # deg/s
    drag_per_m: float = 0.02  # 1/m: drag acceleration = drag_per_m * airspeed^2 (a ~11 deg lean at 10 m/s)
    velocity_tau_s: float = 0.6  # s: the velocity loop's time constant
    l1_time_s: float = 3.0  # s: the loiter's pursuit point, this far ahead at the ground speed
    accept_m: float = ARRIVE_M

    @property
    def alt_band_m(self) -> tuple[float, float]:
        return (self.alt_min_m, self.alt_max_m)


def _speed(v: float | None, af: Any) -> float:
    return max(af.v_min, min(af.v_max, v if v else af.v_cruise))


def takeoff(leg: Takeoff, s: Situation, mem: LegMemory) -> Target:
    """Climb straight up from where the leg began; done 1 m below the take-off altitude."""
    return Target(mem.ax, mem.ay, leg.alt_m, 0.0, MODE_TAKEOFF, s.ac.h >= leg.alt_m - 1.0)


def waypoint(leg: Waypoint, s: Situation, mem: LegMemory) -> Target:
    """Straight to the waypoint; done within the acceptance radius (the dynamics brake to it)."""
    done = math.hypot(leg.x - s.ac.x, leg.y - s.ac.y) < s.af.accept_m and abs(leg.alt_m - s.ac.h) < 2.0
    return Target(leg.x, leg.y, leg.alt_m, _speed(leg.speed_mps, s.af), MODE_AUTO, done)


def hover(leg: Hover, s: Situation, mem: LegMemory) -> Target:
    """To the point, then hold there for `duration_s` counted from arrival."""
    if mem.arrived_t is None and math.hypot(leg.x - s.ac.x, leg.y - s.ac.y) < s.af.accept_m:
        mem.arrived_t = s.t
    done = mem.arrived_t is not None and s.t - mem.arrived_t >= leg.duration_s
    return Target(leg.x, leg.y, leg.alt_m, _speed(leg.speed_mps, s.af), MODE_AUTO, done)


def guided(leg: Guided, s: Situation, mem: LegMemory) -> Target:
    """GUIDED: to the commanded point at the commanded speed, at most v_cruise (as ArduCopter: see
    runtime.airframes.ARDUCOPTER_WPNAV_SPEED_MPS), altitude clamped into the band, then hover there (ArduCopter
    ignores a loiter radius). Never done."""
    lo, hi = alt_band(s.af)
    speed = min(_speed(leg.speed_mps, s.af), s.af.v_cruise)
    return Target(leg.x, leg.y, min(hi, max(lo, leg.alt_m)), speed, MODE_GUIDED, False)


def land(leg: Land, s: Situation, mem: LegMemory) -> Target:
    """RTL: home at the altitude it is at, then straight down; done once on the ground."""
    ac = s.ac
    over = math.hypot(leg.x - ac.x, leg.y - ac.y) < s.af.accept_m
    if over:
        mem.on_final = True
    h = -1.0 if mem.on_final else max(ac.h, 15.0)  # ArduCopter's RTL_ALT 15 m; aims below ground to touch down
    return Target(leg.x, leg.y, h, s.af.v_cruise, MODE_AUTO, ac.landed)


MR_GUIDANCE: dict[type, Guidance] = {Takeoff: takeoff, Waypoint: waypoint, Loiter: loiter, Land: land,
                                     Guided: guided, Hover: hover}


class _RotorPilot(_Pilot):
    """The plan's legs; with a time budget the flight ends in the air at the budget (never a trip home)."""

    def time_to_go_home(self, t: float, x: float, y: float) -> bool:
        return False


class MultirotorFlight(Stepping):
    """A multirotor flight advanced one physics step at a time; the same interface as flight.FixedWingFlight
    (step, set_override, pilot, ac, over, first_loiter_t), so `flight.run_steps` and LiveFlight drive either."""

    def __init__(self, plan: Plan, airframe: Multirotor, wind: Wind, rng: np.random.Generator, dt: float = 0.1,
                 duration_s: float | None = None, max_s: float = 6 * 3600.0) -> None:
        af = airframe
        self.af, self.dt = af, dt
        self.tilt_max = math.radians(af.tilt_max_deg)
        self._start(plan, wind, rng, duration_s if duration_s is not None else max_s,
                    _RotorPilot(plan, duration_s, af.v_cruise))  # the gusts drawn as the fixed-wing's: same stream
        self.ve = self.vn = 0.0
        self.theta = 0.0

    def step(self) -> StepRecord | None:
        """Fly one physics step; the record of the state at its start (None once the flight is over)."""
        step = self._next_step()
        if step is None:
            return None
        af, ac, mem, pilot, dt = self.af, self.ac, self.mem, self.pilot, self.dt
        t = step * dt
        leg = self.override if self.override is not None else pilot.current()
        wE, wN = self.w_e0 + self.ge, self.w_n0 + self.gn
        vg = math.hypot(self.ve, self.vn)
        ac.v = vg
        target = MR_GUIDANCE[type(leg)](leg, Situation(t, ac, af, af.l1_time_s * max(vg, 1.0), self.tilt_max), mem)
        mode = target.mode if self.mode_override is None else self.mode_override
        if self.override is None and mode == MODE_LOITER:
            mode = MODE_AUTO  # a copter circles a mission's loiter in AUTO (NAV_LOITER_TURNS), not in LOITER
        air_e, air_n = self.ve - wE, self.vn - wN
        at_t = (t, ac.x, ac.y, ac.h, self.ve, self.vn, ac.vz, math.hypot(air_e, air_n), ac.psi)
        roll_t, pitch_t, index_t, airborne_t = ac.phi, self.theta, pilot.index, not ac.on_ground
        if target.done and isinstance(self.override, Land):  # RTL's landing: the flight is over
            self.over = True
            return StepRecord(*at_t, 0.0, roll_t, pitch_t, mode, index_t, airborne_t)
        if target.done and self.override is None:
            if not pilot.advance(t, ac.x, ac.y):
                self.over = True
                return StepRecord(*at_t, 0.0, roll_t, pitch_t, mode, index_t, airborne_t)
            mem.next_leg(leg, pilot.current(), ac.x, ac.y, t)
        ae, an = self._accelerate(target)
        yaw_rate = self._yaw_rate(vg)
        self._climb(target)
        phi_cmd, theta_cmd = self._tilt(ae, an, air_e, air_n)
        record = StepRecord(*at_t, yaw_rate, roll_t, pitch_t, mode, index_t, airborne_t)
        self._move(step, leg, (ae, an), yaw_rate, (phi_cmd, theta_cmd))
        return record

    def _accelerate(self, target: Target) -> tuple[float, float]:
        """Horizontal: the acceleration east, north (m/s^2) of a velocity loop (lagged, limited) toward a speed that
        brakes to a stop at the target's point; none on the ground."""
        af, ac = self.af, self.ac
        dx, dy = target.px - ac.x, target.py - ac.y
        d = math.hypot(dx, dy)
        if ac.on_ground:
            return 0.0, 0.0
        brake = 0.8 * af.accel_max
        v_des = min(target.v_mps, math.sqrt(2.0 * brake * d), d / af.velocity_tau_s)
        vde, vdn = (v_des * dx / d, v_des * dy / d) if d > 1e-6 else (0.0, 0.0)
        ae, an = (vde - self.ve) / af.velocity_tau_s, (vdn - self.vn) / af.velocity_tau_s
        a = math.hypot(ae, an)
        if a > af.accel_max:
            ae, an = ae * af.accel_max / a, an * af.accel_max / a
        return ae, an

    def _yaw_rate(self, vg: float) -> float:
        """Yaw toward the ground velocity once moving faster than 1 m/s (ground speed vg), within the yaw-rate
        limit; rad/s."""
        yaw_rate = 0.0
        if vg > 1.0:
            err = wrap(math.atan2(self.ve, self.vn) - self.ac.psi)
            most = math.radians(self.af.yaw_rate_deg) * self.dt
            yaw_rate = max(-most, min(most, err)) / self.dt
        return yaw_rate

    def _climb(self, target: Target) -> None:
        """Vertical: a climb rate toward the target's height within the climb and sink limits (none once landed),
        changed at most 2 m/s^2; climbing off the ground lifts off."""
        af, ac, dt = self.af, self.ac, self.dt
        vz_cmd = max(-af.sink_max, min(af.climb_max, 0.8 * (target.h_m - ac.h)))
        if ac.landed:
            vz_cmd = 0.0
        ac.vz += max(-2.0 * dt, min(2.0 * dt, vz_cmd - ac.vz))
        if ac.on_ground and not ac.landed and ac.vz > 0.0:
            ac.on_ground = False

    def _tilt(self, ae: float, an: float, air_e: float, air_n: float) -> tuple[float, float]:
        """The (roll, pitch) rad that makes the horizontal force, acceleration ae, an plus the drag of the air
        velocity air_e, air_n (m/s), in the body frame, within the tilt limit; level on the ground."""
        ac = self.ac
        drag = self.af.drag_per_m * math.hypot(air_e, air_n)
        fe, fn = ae + drag * air_e, an + drag * air_n
        fwd = fe * math.sin(ac.psi) + fn * math.cos(ac.psi)
        right = fe * math.cos(ac.psi) - fn * math.sin(ac.psi)
        theta_cmd = 0.0 if ac.on_ground else max(-self.tilt_max, min(self.tilt_max, -math.atan(fwd / G)))
        phi_cmd = 0.0 if ac.on_ground else max(-self.tilt_max, min(self.tilt_max, math.atan(right / G)))
        return phi_cmd, theta_cmd

    def _move(self, step: int, leg: Leg, accel: tuple[float, float], yaw_rate: float, tilt: tuple[float, float]
              ) -> None:
        """Integrate the step: velocity by the acceleration (east, north m/s^2), position, heading by yaw_rate
        (rad/s), attitude to the (roll, pitch) tilt; touch down on the landing's final; advance the gusts."""
        ac, dt = self.ac, self.dt
        self.ve += accel[0] * dt
        self.vn += accel[1] * dt
        ac.x += self.ve * dt
        ac.y += self.vn * dt
        ac.h += ac.vz * dt
        ac.psi = (ac.psi + yaw_rate * dt) % (2.0 * math.pi)
        ac.phi, self.theta = tilt
        if not ac.on_ground and ac.h <= 0.0 and isinstance(leg, Land) and self.mem.on_final:
            ac.h, ac.vz, ac.on_ground, ac.landed, ac.phi, self.theta = 0.0, 0.0, True, True, 0.0, 0.0
            self.ve = self.vn = 0.0
        ac.h = max(ac.h, 0.0)
        self.ge = self.rho * self.ge + self.gust_noise[step, 0]
        self.gn = self.rho * self.gn + self.gust_noise[step, 1]

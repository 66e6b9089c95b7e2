"""Fixed-wing point-mass kinematics with L1-style pursuit guidance, bank/climb/speed limits and wind.

State per step (dt, default 0.1 s): position (x east, y north, h above home, m), airspeed V (m/s), air heading psi
(rad from north, clockwise), bank phi (rad), climb rate. The heading rate of a coordinated turn is
g*tan(phi)/V, and |phi| <= bank limit, so the air-relative turn radius V^2/(g*tan(phi)) never drops below
V^2/(g*tan(phi_max)). Ground velocity = air velocity + wind (steady + Ornstein-Uhlenbeck gusts).

Guidance chases a point L1 ahead on the line or circle being tracked with lateral acceleration 2*Vg^2*sin(eta)/L
(ArduPilot's L1 law); for a point on a circle of radius R this is exactly V^2/R, so circles are flown true.
The loop is plain Python floats on purpose: numpy scalars are ~10x slower per operation. Guidance (where to fly, per
leg type) is guidance.py; this module is the pilot (which leg), the airframe's response and the per-step record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from rssiloc.services.simulator.guidance import (
    GUIDANCE,
    MODE_AUTO,
    MODE_LOITER,
    MODE_TAKEOFF,
    Aircraft,
    G,
    LegMemory,
    Situation,
    Target,
    wrap,
)
from rssiloc.services.simulator.plan import Land, Leg, Plan

Array = npt.NDArray[np.float64]
HOME_MARGIN_S = 120.0  # descent, gate circle and roll-out, beyond the straight-line trip home


@dataclass(frozen=True)
class Airframe:
    """Limits of the aircraft (SI units)."""

    v_min: float = 15.0  # m/s airspeed, stall margin
    v_max: float = 25.0
    v_cruise: float = 20.0
    v_approach: float = 16.0
    bank_max_deg: float = 35.0
    roll_rate_deg: float = 60.0  # deg/s
    climb_max: float = 4.0  # m/s
    sink_max: float = 3.0  # m/s
    accel_max: float = 1.0  # m/s^2 airspeed change in flight
    ground_accel: float = 3.0  # m/s^2 take-off roll
    ground_decel: float = 2.0  # m/s^2 roll-out braking
    rotate_speed: float = 15.0  # m/s lift-off
    l1_time_s: float = 4.0  # L1 distance = l1_time * ground speed (ArduPilot period 17 s, damping 0.75)
    accept_m: float = 30.0  # waypoint acceptance radius

    def tightest_loiter_m(self, airspeed: float | None = None) -> float:
        """The tightest circle guidance flies at `airspeed` (default cruise), m: 1.1 V^2 / (g tan(bank limit)), the
        radius a smaller loiter radius is widened to (64 m at 20 m/s); wind widens the flown circle further."""
        v = max(self.v_cruise if airspeed is None else airspeed, self.v_min)
        return 1.1 * v * v / (G * math.tan(math.radians(self.bank_max_deg)))


@dataclass(frozen=True)
class Wind:
    """Steady wind blowing FROM `from_deg` at `speed` m/s, plus gusts of std `gust_std` m/s per axis with
    correlation time `gust_tau_s` (first-order Gauss-Markov, a crude Dryden)."""

    speed: float = 0.0
    from_deg: float = 0.0
    gust_std: float = 0.0
    gust_tau_s: float = 5.0

    def steady_en(self) -> tuple[float, float]:
        to = math.radians(self.from_deg + 180.0)
        return self.speed * math.sin(to), self.speed * math.cos(to)


@dataclass
class Trajectory:
    """The true flight at every physics step; all arrays shape (S,)."""

    t: Array  # s since start
    x: Array  # m east of home
    y: Array  # m north of home
    h: Array  # m above home
    ve: Array  # m/s ground velocity east
    vn: Array
    vu: Array  # m/s up
    airspeed: Array  # m/s
    yaw: Array  # rad, air heading from north
    yaw_rate: Array  # rad/s
    roll: Array  # rad, bank, right wing down positive
    pitch: Array  # rad
    mode: npt.NDArray[np.int64]  # ArduPlane custom_mode
    leg: npt.NDArray[np.int64]  # index into `legs`
    legs: list[Leg]
    first_loiter_t: tuple[float, float]  # (start, end) s of the first loiter, counted from on-circle
    airborne: npt.NDArray[np.bool_]

    @classmethod
    def from_steps(cls, steps: list[StepRecord], legs: list[Leg], first_loiter_t: tuple[float, float]
                   ) -> Trajectory:
        """The arrays of a list of per-step records (one column per StepRecord field, in STEP_DTYPE's types)."""
        rec = np.array(steps, dtype=STEP_DTYPE)
        cols = {name: np.ascontiguousarray(rec[name]) for name in StepRecord._fields}
        return cls(**cols, legs=legs, first_loiter_t=first_loiter_t)


class StepRecord(NamedTuple):
    """The flight at one physics step, t (before integrating): Trajectory's columns, one row."""

    t: float  # s since start
    x: float  # m east of home
    y: float  # m north of home
    h: float  # m above home
    ve: float  # m/s ground velocity east
    vn: float
    vu: float  # m/s up
    airspeed: float  # m/s
    yaw: float  # rad, air heading from north
    yaw_rate: float  # rad/s (the rate the step then turns at)
    roll: float  # rad
    pitch: float  # rad (the step's climb angle + trim AoA)
    mode: int  # ArduPlane custom_mode
    leg: int  # index into the flown legs
    airborne: bool


STEP_DTYPE = np.dtype([(name, np.int64 if name in ("mode", "leg") else bool if name == "airborne" else np.float64)
                       for name in StepRecord._fields])


class _Pilot:
    """Iterates the plan's legs; repeats the survey while there is time left before `duration_s`."""

    def __init__(self, plan: Plan, duration_s: float | None, v_cruise: float) -> None:
        self.plan = plan
        self.duration_s = duration_s
        self.v_cruise = v_cruise
        self.legs: list[Leg] = [plan.takeoff, plan.first_loiter, *plan.survey]
        self.index = 0
        self.returning = False

    def current(self) -> Leg:
        return self.legs[self.index]

    def advance(self, t: float, x: float, y: float) -> bool:
        """Move to the next leg; False when the flight is over."""
        if isinstance(self.legs[self.index], Land):
            return False
        self.index += 1
        if self.index < len(self.legs):
            return True
        if self.duration_s is not None and self.plan.survey and not self.returning:
            self.legs.extend(self.plan.survey)  # fly the survey again until it is time to come home
            return True
        self.go_home()
        return True

    def go_home(self) -> None:
        """Abandon what is left of the survey: the next (and last) leg is the landing."""
        self.returning = True
        del self.legs[self.index:]
        self.legs.append(self.plan.land)

    def time_to_go_home(self, t: float, x: float, y: float) -> bool:
        """With a duration, leave the survey when flying home (at cruise) and landing would just fit."""
        if self.duration_s is None or self.returning or self.index < 2:
            return False
        home_s = (math.hypot(x, y) + 2.0 * self.plan.land.approach_m) / self.v_cruise + HOME_MARGIN_S
        return t + home_s >= self.duration_s


class Stepping:
    """What every airframe's step-by-step flight shares: the wind's gusts, the pilot, the aircraft's state, the guided
    override, the step counter, the first loiter's times. A subclass sets its airframe's own terms, then calls
    `_start`."""

    ac: Aircraft
    mem: LegMemory
    dt: float
    index: int
    n_steps: int
    over: bool
    override: Leg | None
    mode_override: int | None

    def _start(self, plan: Plan, wind: Wind, rng: np.random.Generator, limit_s: float, pilot: _Pilot) -> None:
        """The state every flight starts from: gust noise for every step of `limit_s` s (the flight's only draw from
        `rng`), `pilot` flying `plan`, the aircraft at take-off heading, step 0, no override."""
        self.w_e0, self.w_n0 = wind.steady_en()
        self.rho = math.exp(-self.dt / wind.gust_tau_s)
        gust_k = wind.gust_std * math.sqrt(1.0 - self.rho * self.rho)
        self.n_steps = round(limit_s / self.dt) + 1
        self.gust_noise = rng.standard_normal((self.n_steps, 2)) * gust_k
        self.pilot = pilot
        self.ac = Aircraft(psi=math.radians(plan.takeoff.heading_deg))
        self.mem = LegMemory()
        self.ge = self.gn = 0.0
        self.index = 0  # the next step to fly
        self.over = False
        self.override = None
        self.mode_override = None

    def set_override(self, leg: Leg | None, mode: int | None = None) -> None:
        """Fly `leg` (None: back to the plan's current leg, from where the aircraft is) reporting `mode`."""
        ac = self.ac
        self.override, self.mode_override = leg, mode
        self.mem.begin(ac.x, ac.y, self.index * self.dt)
        self.mem.loiter_angle, self.mem.loiter_prev = 0.0, None

    def _next_step(self) -> int | None:
        """The index of the step to fly now, counted; None once the flight is over."""
        if self.over or self.index >= self.n_steps:
            self.over = True
            return None
        self.index += 1
        return self.index - 1

    def first_loiter_t(self, last_t: float) -> tuple[float, float]:
        """The first loiter's (start, end) s on the circle; an unfinished one ends at `last_t`."""
        first = self.mem.first_loiter_t
        if math.isnan(first[1]) and not math.isnan(first[0]):
            first[1] = float(last_t)
        return float(first[0]), float(first[1])


class FixedWingFlight(Stepping):
    """The fixed-wing flight advanced one physics step at a time (what `fly` loops over, and what LiveFlight drives).

    `override` is a leg flown instead of the plan's current one (GUIDED's target, a LOITER switch): never done,
    and while it is set the pilot does not leave for home; `mode_override` replaces the mode guidance reports."""

    def __init__(self, plan: Plan, airframe: Airframe, wind: Wind, rng: np.random.Generator, dt: float = 0.1,
                 duration_s: float | None = None, max_s: float = 6 * 3600.0) -> None:
        af = airframe
        self.af, self.dt = af, dt
        self.bank_max = math.radians(af.bank_max_deg)
        self.roll_step = math.radians(af.roll_rate_deg) * dt
        self._start(plan, wind, rng, duration_s if duration_s is not None else max_s,
                    _Pilot(plan, duration_s, af.v_cruise))

    def step(self) -> StepRecord | None:
        """Fly one physics step; the record of the state at its start (None once the flight is over)."""
        step = self._next_step()
        if step is None:
            return None
        af, ac, mem, pilot, dt = self.af, self.ac, self.mem, self.pilot, self.dt
        t = step * dt
        if step % 10 == 0 and self.override is None and pilot.time_to_go_home(t, ac.x, ac.y):
            pilot.go_home()
            mem.begin(ac.x, ac.y, t)
        leg = self.override if self.override is not None else pilot.current()
        wE = self.w_e0 + self.ge
        wN = self.w_n0 + self.gn
        vg_e = ac.v * math.sin(ac.psi) + (0.0 if ac.on_ground else wE)
        vg_n = ac.v * math.cos(ac.psi) + (0.0 if ac.on_ground else wN)
        vg = max(math.hypot(vg_e, vg_n), 1.0)
        l1 = af.l1_time_s * vg
        target = GUIDANCE[type(leg)](leg, Situation(t, ac, af, l1, self.bank_max), mem)
        mode = target.mode if self.mode_override is None else self.mode_override
        # the state at t, before integrating; the rate and climb angle the step flies complete the record
        at_t = (t, ac.x, ac.y, ac.h, vg_e, vg_n, ac.vz, ac.v, ac.psi)
        roll_t, index_t, airborne_t = ac.phi, pilot.index, not ac.on_ground

        if target.done and self.override is None:
            if not pilot.advance(t, ac.x, ac.y):
                self.over = True
                return StepRecord(*at_t, 0.0, roll_t, 0.0, mode, index_t, airborne_t)
            mem.next_leg(leg, pilot.current(), ac.x, ac.y, t)

        psi_rate = self._bank(target, vg_e, vg_n, vg, l1)
        self._hold_speed(target)
        self._climb(target)
        ac.psi = (ac.psi + psi_rate * dt) % (2.0 * math.pi)
        pitch = math.atan2(ac.vz, max(ac.v, 1.0)) + (math.radians(2.0) if not ac.on_ground else 0.0)  # + trim AoA
        record = StepRecord(*at_t, psi_rate, roll_t, pitch, mode, index_t, airborne_t)
        self._move(step, leg, wE, wN)
        return record

    def _bank(self, target: Target, vg_e: float, vg_n: float, vg: float, l1: float) -> float:
        """Lateral: L1 pursuit of the target (ground velocity vg_e, vg_n, speed vg m/s; L1 distance l1 m) -> bank,
        rolled toward at the roll-rate limit -> the heading rate the step turns at, rad/s (0 on the ground)."""
        af, ac = self.af, self.ac
        tx, ty = target.px - ac.x, target.py - ac.y
        dist = max(math.hypot(tx, ty), 1.0)
        # ArduPilot clamps eta to +-90 deg: a target behind would otherwise give sin(eta) ~ 0 and no turn at all
        eta = max(-0.5 * math.pi, min(0.5 * math.pi, wrap(math.atan2(tx, ty) - math.atan2(vg_e, vg_n))))
        if ac.on_ground:
            phi_cmd = 0.0
            psi_rate = 0.0
        else:
            a_lat = 2.0 * vg * vg * math.sin(eta) / min(max(dist, 0.5 * l1), l1)  # L1 law: far targets turn at L1
            phi_cmd = max(-self.bank_max, min(self.bank_max, math.atan(a_lat / G)))
        ac.phi += max(-self.roll_step, min(self.roll_step, phi_cmd - ac.phi))
        if not ac.on_ground:
            psi_rate = G * math.tan(ac.phi) / max(ac.v, af.v_min)
        return psi_rate

    def _hold_speed(self, target: Target) -> None:
        """Airspeed: the take-off roll's acceleration or the roll-out's braking on the ground, else toward the
        target's speed within the airframe's acceleration and speed limits."""
        af, ac, dt = self.af, self.ac, self.dt
        if ac.on_ground:
            if ac.landed:
                ac.v = max(0.0, ac.v - af.ground_decel * dt)
            else:
                ac.v = min(ac.v + af.ground_accel * dt, af.v_cruise)
        else:
            v_cmd = max(af.v_min, min(af.v_max, target.v_mps))
            ac.v += max(-af.accel_max * dt, min(af.accel_max * dt, v_cmd - ac.v))
            ac.v = max(af.v_min, min(af.v_max, ac.v))

    def _climb(self, target: Target) -> None:
        """Vertical: lift-off at the rotate speed; in the air, a climb rate toward the target's height within the
        climb and sink limits, changed at most 2 m/s^2."""
        af, ac, dt = self.af, self.ac, self.dt
        if ac.on_ground:
            ac.vz = 0.0
            if ac.v >= af.rotate_speed and not ac.landed:
                ac.on_ground = False
        else:
            vz_cmd = max(-af.sink_max, min(af.climb_max, 0.5 * (target.h_m - ac.h)))
            ac.vz += max(-2.0 * dt, min(2.0 * dt, vz_cmd - ac.vz))

    def _move(self, step: int, leg: Leg, wE: float, wN: float) -> None:
        """Integrate the position over the step (air velocity plus the wind wE, wN m/s once airborne), touch down
        on the landing's final, and advance the gusts with step `step`'s noise."""
        ac, dt = self.ac, self.dt
        ac.x += (ac.v * math.sin(ac.psi) + (0.0 if ac.on_ground else wE)) * dt
        ac.y += (ac.v * math.cos(ac.psi) + (0.0 if ac.on_ground else wN)) * dt
        ac.h += ac.vz * dt
        if not ac.on_ground and ac.h <= 0.0 and isinstance(leg, Land) and self.mem.on_final:
            ac.h, ac.vz, ac.on_ground, ac.phi, ac.landed = 0.0, 0.0, True, 0.0, True
        ac.h = max(ac.h, 0.0)
        self.ge = self.rho * self.ge + self.gust_noise[step, 0]
        self.gn = self.rho * self.gn + self.gust_noise[step, 1]


def run_steps(flight: FixedWingFlight | Any) -> Trajectory:
    """Step `flight` until it is over; its Trajectory."""
    steps: list[StepRecord] = []
    while (rec := flight.step()) is not None:
        steps.append(rec)
    return Trajectory.from_steps(steps, list(flight.pilot.legs), flight.first_loiter_t(steps[-1].t))


def fly(plan: Plan, airframe: Airframe, wind: Wind, rng: np.random.Generator, dt: float = 0.1,
        duration_s: float | None = None, max_s: float = 6 * 3600.0) -> Trajectory:
    """Fly `plan` from home on the ground until landed and stopped, or until `duration_s` (then cut mid-air)."""
    return run_steps(FixedWingFlight(plan, airframe, wind, rng, dt, duration_s, max_s))


__all__ = ["MODE_AUTO", "MODE_LOITER", "MODE_TAKEOFF", "Airframe", "FixedWingFlight", "G", "StepRecord", "Trajectory",
           "Wind", "fly", "run_steps"]

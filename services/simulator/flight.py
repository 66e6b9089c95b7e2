"""Fixed-wing point-mass kinematics with L1-style pursuit guidance, bank/climb/speed limits and wind.

State per step (dt, default 0.1 s): position (x east, y north, h above home, m), airspeed V (m/s), air heading psi
(rad from north, clockwise), bank phi (rad), climb rate. The heading rate of a coordinated turn is
g*tan(phi)/V, and |phi| <= bank limit, so the air-relative turn radius V^2/(g*tan(phi)) never drops below
V^2/(g*tan(phi_max)). Ground velocity = air velocity + wind (steady + Ornstein-Uhlenbeck gusts).

Guidance chases a point L1 ahead on the line or circle being tracked with lateral acceleration 2*Vg^2*sin(eta)/L
(ArduPilot's L1 law); for a point on a circle of radius R this is exactly V^2/R, so circles are flown true.
The loop is plain Python floats on purpose: numpy scalars are ~10x slower per operation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from rssiloc.services.simulator.plan import Land, Leg, Loiter, Plan, Takeoff, Waypoint

G = 9.80665
Array = npt.NDArray[np.float64]

# Flight modes as ArduPlane numbers them (HEARTBEAT custom_mode)
MODE_AUTO = 10
MODE_LOITER = 12
MODE_TAKEOFF = 13
HOME_MARGIN_S = 120.0  # descent, gate circle and roll-out, beyond the straight-line trip home
GATE_LOITER_M = 150.0  # radius of the descending circle at the approach gate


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


def _circle_point(x: float, y: float, cx: float, cy: float, radius: float, l1: float, clockwise: bool
                  ) -> tuple[float, float]:
    """The pursuit point on a circle, an arc of L1 ahead of the aircraft's angular position around (cx, cy)."""
    theta = math.atan2(y - cy, x - cx)
    delta = min(l1 / max(radius, 1.0), 1.0) * (-1.0 if clockwise else 1.0)
    return cx + radius * math.cos(theta + delta), cy + radius * math.sin(theta + delta)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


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


def fly(plan: Plan, airframe: Airframe, wind: Wind, rng: np.random.Generator, dt: float = 0.1,
        duration_s: float | None = None, max_s: float = 6 * 3600.0) -> Trajectory:
    """Fly `plan` from home on the ground until landed and stopped, or until `duration_s` (then cut mid-air)."""
    af = airframe
    bank_max = math.radians(af.bank_max_deg)
    roll_step = math.radians(af.roll_rate_deg) * dt
    w_e0, w_n0 = wind.steady_en()
    rho = math.exp(-dt / wind.gust_tau_s)
    gust_k = wind.gust_std * math.sqrt(1.0 - rho * rho)
    limit = duration_s if duration_s is not None else max_s
    n_steps = int(round(limit / dt)) + 1
    gust_noise = rng.standard_normal((n_steps, 2)) * gust_k
    pilot = _Pilot(plan, duration_s, af.v_cruise)

    x = y = h = 0.0
    psi = math.radians(plan.takeoff.heading_deg)
    phi = 0.0
    v = 0.0
    vz = 0.0
    ge = gn = 0.0
    on_ground = True
    ax, ay = 0.0, 0.0  # start of the current line leg
    leg_t0 = 0.0
    loiter_angle = 0.0
    loiter_prev: float | None = None
    first_t = [math.nan, math.nan]
    on_final = False
    landed = False

    cols: list[list[float]] = [[] for _ in range(13)]
    mode_col: list[int] = []
    leg_col: list[int] = []
    air_col: list[bool] = []

    for step in range(n_steps):
        t = step * dt
        if step % 10 == 0 and pilot.time_to_go_home(t, x, y):
            pilot.go_home()
            ax, ay, leg_t0 = x, y, t
        leg = pilot.current()
        wE = w_e0 + ge
        wN = w_n0 + gn
        # --- guidance: target point, altitude and airspeed for this leg --------------------------------------
        v_cmd = af.v_cruise
        h_cmd = h
        px, py = x, y
        done = False
        mode = MODE_AUTO
        vg_e = v * math.sin(psi) + (0.0 if on_ground else wE)
        vg_n = v * math.cos(psi) + (0.0 if on_ground else wN)
        vg = max(math.hypot(vg_e, vg_n), 1.0)
        l1 = af.l1_time_s * vg
        if isinstance(leg, Takeoff):
            mode = MODE_TAKEOFF
            hd = math.radians(leg.heading_deg)
            px, py = x + l1 * math.sin(hd), y + l1 * math.cos(hd)
            h_cmd = leg.alt_m
            done = h >= leg.alt_m - 5.0
        elif isinstance(leg, Waypoint):
            v_cmd = leg.speed_mps or af.v_cruise
            h_cmd = leg.alt_m
            dx, dy = leg.x - ax, leg.y - ay
            length = math.hypot(dx, dy)
            if length < 1.0:
                px, py = leg.x, leg.y
                done = True
            else:
                ux, uy = dx / length, dy / length
                s = (x - ax) * ux + (y - ay) * uy
                sa = min(s + l1, length + l1)
                px, py = ax + ux * sa, ay + uy * sa
                done = s >= length or math.hypot(leg.x - x, leg.y - y) < af.accept_m
            if t - leg_t0 > 3.0 * (length + 500.0) / af.v_min:  # unreachable (inside the turn circle): give up
                done = True
        elif isinstance(leg, Loiter):
            mode = MODE_LOITER if leg.first else MODE_AUTO
            v_cmd = leg.speed_mps or af.v_cruise
            h_cmd = leg.alt_m
            rx, ry = x - leg.x, y - leg.y
            r = math.hypot(rx, ry)
            theta = math.atan2(ry, rx)
            # a circle tighter than the bank limit allows is flown at the tightest radius (+10 %), as ArduPlane does
            radius = max(leg.radius_m, 1.1 * max(v, af.v_min) ** 2 / (G * math.tan(bank_max)))
            px, py = _circle_point(x, y, leg.x, leg.y, radius, l1, leg.clockwise)
            on_circle = abs(r - radius) < 0.1 * radius + 10.0 and abs(h - leg.alt_m) < 15.0
            if on_circle or loiter_prev is not None:
                if loiter_prev is None:
                    loiter_prev = theta
                    if leg.first:
                        first_t[0] = t
                loiter_angle += abs(_wrap(theta - loiter_prev))
                loiter_prev = theta
            done = loiter_angle >= 2.0 * math.pi * leg.turns
            if t - leg_t0 > 3.0 * (2 * math.pi * leg.radius_m * leg.turns + 2000.0) / af.v_min:
                done = True
            if done and leg.first:
                first_t[1] = t
        elif isinstance(leg, Land):
            hd = math.radians(leg.heading_deg)
            ux, uy = math.sin(hd), math.cos(hd)
            s = (x - leg.x) * ux + (y - leg.y) * uy  # along the runway, negative before touchdown
            gate_x, gate_y = leg.x - ux * leg.approach_m, leg.y - uy * leg.approach_m
            v_cmd = af.v_approach
            to_gate = math.hypot(gate_x - x, gate_y - y)
            high = h > leg.approach_alt_m + 10.0
            if not on_final and to_gate < 2.0 * af.accept_m and not high:
                on_final = True
            if on_final:
                px, py = leg.x + ux * (s + l1), leg.y + uy * (s + l1)
                # aim 2 m below the runway so the glide ends in a touchdown near (x, y), not a float
                h_cmd = leg.approach_alt_m * min(1.0, max(0.0, -s / leg.approach_m)) - 2.0
            elif high and to_gate < GATE_LOITER_M + 100.0:
                # too high at the gate: spiral down around it first, as ArduPlane's loiter-to-altitude does
                px, py = _circle_point(x, y, gate_x, gate_y, GATE_LOITER_M, l1, True)
                h_cmd = leg.approach_alt_m
            else:
                px, py = gate_x, gate_y
                h_cmd = leg.approach_alt_m
            done = landed and v == 0.0
        # --- record the state at t, before integrating ------------------------------------------------------
        for col, val in zip(cols, (t, x, y, h, vg_e, vg_n, vz, v, psi, 0.0, phi, 0.0, 0.0), strict=True):
            col.append(val)
        mode_col.append(mode)
        leg_col.append(pilot.index)
        air_col.append(not on_ground)

        if done:
            if not pilot.advance(t, x, y):
                break
            nxt = pilot.current()
            if isinstance(leg, Waypoint):
                ax, ay = leg.x, leg.y
            else:
                ax, ay = x, y
            if isinstance(nxt, Loiter):
                loiter_angle, loiter_prev = 0.0, None
            leg_t0 = t

        # --- lateral: L1 pursuit -> bank -> heading rate ----------------------------------------------------
        tx, ty = px - x, py - y
        dist = max(math.hypot(tx, ty), 1.0)
        # ArduPilot clamps eta to +-90 deg: a target behind would otherwise give sin(eta) ~ 0 and no turn at all
        eta = max(-0.5 * math.pi, min(0.5 * math.pi, _wrap(math.atan2(tx, ty) - math.atan2(vg_e, vg_n))))
        if on_ground:
            phi_cmd = 0.0
            psi_rate = 0.0
        else:
            a_lat = 2.0 * vg * vg * math.sin(eta) / min(max(dist, 0.5 * l1), l1)  # L1 law: far targets turn at L1
            phi_cmd = max(-bank_max, min(bank_max, math.atan(a_lat / G)))
        phi += max(-roll_step, min(roll_step, phi_cmd - phi))
        if not on_ground:
            psi_rate = G * math.tan(phi) / max(v, af.v_min)
        # --- speed ------------------------------------------------------------------------------------------
        if on_ground:
            if landed:
                v = max(0.0, v - af.ground_decel * dt)
            else:
                v = min(v + af.ground_accel * dt, af.v_cruise)
        else:
            v_cmd = max(af.v_min, min(af.v_max, v_cmd))
            v += max(-af.accel_max * dt, min(af.accel_max * dt, v_cmd - v))
            v = max(af.v_min, min(af.v_max, v))
        # --- vertical ---------------------------------------------------------------------------------------
        if on_ground:
            vz = 0.0
            if v >= af.rotate_speed and not landed:
                on_ground = False
        else:
            vz_cmd = max(-af.sink_max, min(af.climb_max, 0.5 * (h_cmd - h)))
            vz += max(-2.0 * dt, min(2.0 * dt, vz_cmd - vz))
        # --- integrate --------------------------------------------------------------------------------------
        psi = (psi + psi_rate * dt) % (2.0 * math.pi)
        cols[9][-1] = psi_rate
        cols[11][-1] = math.atan2(vz, max(v, 1.0)) + (math.radians(2.0) if not on_ground else 0.0)  # + trim AoA
        x += (v * math.sin(psi) + (0.0 if on_ground else wE)) * dt
        y += (v * math.cos(psi) + (0.0 if on_ground else wN)) * dt
        h += vz * dt
        if not on_ground and h <= 0.0 and isinstance(leg, Land) and on_final:
            h, vz, on_ground, phi, landed = 0.0, 0.0, True, 0.0, True
        h = max(h, 0.0)
        ge = rho * ge + gust_noise[step, 0]
        gn = rho * gn + gust_noise[step, 1]

    arr = [np.asarray(c, dtype=float) for c in cols]
    if math.isnan(first_t[1]) and not math.isnan(first_t[0]):
        first_t[1] = float(arr[0][-1])
    return Trajectory(
        t=arr[0], x=arr[1], y=arr[2], h=arr[3], ve=arr[4], vn=arr[5], vu=arr[6], airspeed=arr[7], yaw=arr[8],
        yaw_rate=arr[9], roll=arr[10], pitch=arr[11], mode=np.asarray(mode_col, dtype=np.int64),
        leg=np.asarray(leg_col, dtype=np.int64), legs=list(pilot.legs),
        first_loiter_t=(float(first_t[0]), float(first_t[1])), airborne=np.asarray(air_col, dtype=bool),
    )

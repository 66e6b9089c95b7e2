"""`LiveFlight`: a simulated flight advanced one physics step (DT_S = 0.1 s) at a time, that obeys guided commands
as ArduPilot does. Pure (no Zenoh, no sockets), deterministic for a seed.

Entry: `LiveFlight.step()`, `command(cmd)`, `set_mode`. Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from rssiloc.schemas.messages import AutopilotState, GuidanceCommand, RssiSample, SimTruth, VehiclePosition
from rssiloc.services.runtime.geo.frame import LocalFrame
from rssiloc.services.simulator import modes as M
from rssiloc.services.simulator import sensor as S
from rssiloc.services.simulator.api import DT_S, N_CHANNELS, VEHICLE_SYSID, SimResult, flight_of, iso_to_ns, leg_truth
from rssiloc.services.simulator.channel import ReceiverPoses, received_power_of_draws, shadowing_for
from rssiloc.services.simulator.flight import Airframe, StepRecord, Trajectory
from rssiloc.services.simulator.gps import fix_every, gps_errors
from rssiloc.services.simulator.guidance import (
    DEFAULT_LOITER_RADIUS_M,
    MODE_AUTO,
    MODE_GUIDED,
    MODE_LOITER,
    MODE_RTL,
    alt_band,
)
from rssiloc.services.simulator.multirotor import Multirotor
from rssiloc.services.simulator.plan import Guided, Hover, Land, Loiter
from rssiloc.services.simulator.scenarios import Scenario, Streams, build
from rssiloc.services.simulator.truth import LinkTruth, LoiterTruth, SimulationTruth

AIRFRAMES = ("fixed-wing", "multirotor")
TWO_PI = np.float64(2.0 * np.pi)
PI = np.float64(np.pi)


class StepOutput(NamedTuple):
    """What one physics step produced: its source time (UNIX ns), the sensor reports that became due (one
    RssiSample per channel with a reading, position and attitude as ingest publishes them), a 5 Hz GPS fix when
    due, a 1 Hz heartbeat when due."""

    t_ns: int
    samples: list[RssiSample]
    position: VehiclePosition | None
    autopilot: AutopilotState | None


def with_airframe(sc: Scenario, airframe: str | None) -> Scenario:
    """`sc` flown by `airframe` ("fixed-wing" | "multirotor"; None: its own) with that airframe's default limits."""
    if airframe is None or airframe == sc.airframe_kind:
        return sc
    if airframe not in AIRFRAMES:
        raise ValueError(f"unknown airframe {airframe!r}; choose from {', '.join(AIRFRAMES)}")
    return dataclasses.replace(sc, airframe=Multirotor() if airframe == "multirotor" else Airframe(),
                               airframe_kind=airframe)


class LiveFlight:
    """A simulated flight advanced one physics step (DT_S = 0.1 s) at a time, that obeys guided commands.

    `duration_s` (default: the scenario's time budget, else its whole plan, at most 6 h) bounds the flight;
    `t0_ns` moves the clock's start (default: the scenario's epoch); `guided_until_s`: the simulated pilot takes
    the aircraft back out of GUIDED into LOITER this many s after take-off (if it is in GUIDED then)."""

    def __init__(self, scenario: str | Scenario, seed: int, *, airframe: str | None = None,
                 guided_after_s: float | None = None, vehicle: str = "v1", duration_s: float | None = None,
                 t0_ns: int | None = None, guided_until_s: float | None = None) -> None:
        sc = build(scenario, seed) if isinstance(scenario, str) else scenario
        sc = with_airframe(sc, airframe)
        self.scenario = sc
        self.seed = int(seed)
        self.vehicle = vehicle
        self.airframe = sc.airframe_kind
        self.dt_s = DT_S
        self.guided_after_s = guided_after_s
        self.guided_until_s = guided_until_s
        self.t0_ns = iso_to_ns(sc.t0_iso) if t0_ns is None else int(t0_ns)
        self.t_ns = self.t0_ns
        self.frame = LocalFrame(sc.home[0], sc.home[1])
        self.home = (float(sc.home[0]), float(sc.home[1]), float(sc.home[2]))
        st = Streams.from_seed(seed)
        self.duration_s = duration_s if duration_s is not None else sc.time_budget_s
        self._flight = flight_of(sc, st.flight, self.duration_s)
        n = self._flight.n_steps
        # the GPS error of every fix the flight can have, drawn as gps_fixes draws it
        self._fix_every = fix_every(sc.gps, DT_S)
        self._gps = gps_errors(sc.gps, st.gps, len(range(0, n, self._fix_every)), self._fix_every, DT_S)
        # the channel: a shadowing field per link, and every read's fading and noise, drawn as simulate draws them
        model = sc.sensor
        self._per_window = round(model.read_hz * model.window_s)
        self._read_every = max(1, round(1.0 / (model.read_hz * DT_S)))
        n_reads = len(range(0, n, self._read_every))
        self._links = []
        for link in sc.links:
            shadow = shadowing_for(link, st.shadowing)
            if link.fading == "none":
                re_n = im_n = np.zeros(n_reads)
            else:
                re_n, im_n = st.fading.standard_normal(n_reads), st.fading.standard_normal(n_reads)
            self._links.append((link, shadow, re_n, im_n, st.fading.exponential(1.0, n_reads)))
        self._used = sorted(link.channel for link in sc.links)
        self._report_every = round(sc.gps.rate_hz / model.rate_hz) * self._fix_every  # steps per sensor report
        self._reads: list[tuple[float, float, float, float, float, float]] = []  # (x, y, h, roll, pitch, yaw)
        self._records: list[StepRecord] = []
        self._unwrap = np.float64(0.0)  # np.unwrap's running correction of the yaw
        self._mode: int | None = None  # a mode set by the pilot or the link (None: the plan's own)
        self._pilot_switched = False
        self._pilot_took_back = False
        self._scans = 0
        self.report_due = False  # the last step was a sensor report's instant (even one with no reading)
        self.last_rssi: np.ndarray | None = None  # (8,) dBm of the last report, NaN = no reading
        self._speed: float | None = None  # DO_CHANGE_SPEED's m/s, kept until the mode changes (as ArduPilot does)
        self.commands_accepted = 0
        self.commands_rejected = 0

    # --- what the flight is ------------------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        """The flight is over (time budget used, landed, or RTL finished)."""
        return bool(self._flight.over or self._flight.index >= self._flight.n_steps)

    @property
    def mode(self) -> int:
        """The autopilot's mode now, as ArduPlane numbers it (guidance.MODE_*)."""
        if self._mode is not None:
            return self._mode
        if not self._records:
            return M.PLANE_TAKEOFF
        last = int(self._records[-1].mode)
        return MODE_AUTO if last == MODE_GUIDED else last  # back in the plan: its own modes from the next step

    @property
    def custom_mode(self) -> int:
        """The mode now as HEARTBEAT's custom_mode (ArduPlane's or ArduCopter's numbers)."""
        return M.reported(self.mode, self.airframe)

    @property
    def truth(self) -> SimTruth:
        """The transmitters, the beacon and the first loiter (its times once flown)."""
        sc, fl = self.scenario, self.scenario.plan.first_loiter
        lat, lon = self.frame.to_geodetic([fl.x], [fl.y])
        start, end = self._flight.mem.first_loiter_t

        def ns(s: float) -> int | None:
            return None if math.isnan(s) else self.t0_ns + round(s * 1e9)
        return SimTruth(
            t_ns=self.t0_ns, vehicle=self.vehicle, scenario=sc.name, seed=self.seed,
            transmitters=(*(LinkTruth.of(link, self.frame).message() for link in sc.targets),
                          LinkTruth.of(sc.beacon, self.frame).message()),
            loiter_lat=float(lat[0]), loiter_lon=float(lon[0]), loiter_radius_m=fl.radius_m,
            loiter_t_start_ns=ns(start), loiter_t_end_ns=ns(end))

    @property
    def last_record(self) -> StepRecord | None:
        """The true state of the last step flown (None before the first)."""
        return self._records[-1] if self._records else None

    def simulation_truth(self) -> SimulationTruth:
        """The flight's truth as `simulate` types it (the `--truth` JSON): the plan's legs as flown so far (the
        guided targets are not legs of the plan), the scans and duration so far."""
        sc, first = self.scenario, self.scenario.plan.first_loiter
        lo_lat, lo_lon = self.frame.to_geodetic([first.x], [first.y])
        start, end = self._flight.mem.first_loiter_t
        last_t = self._records[-1].t if self._records else 0.0
        flown = self._flight.pilot.legs[:self._flight.pilot.index + 1]
        return SimulationTruth(
            scenario=sc.name, seed=self.seed, vehicle_sysid=VEHICLE_SYSID, t0_ns=self.t0_ns, home=self.home,
            transmitters=tuple(LinkTruth.of(link, self.frame) for link in sc.targets),
            beacon=LinkTruth.of(sc.beacon, self.frame),
            loiter=LoiterTruth(float(lo_lat[0]), float(lo_lon[0]), first.radius_m, first.alt_m, first.turns,
                               None if math.isnan(start) else self.t0_ns + round(start * 1e9),
                               None if math.isnan(end) else self.t0_ns + round(end * 1e9)),
            sensor=sc.sensor, gps=sc.gps, wind=sc.wind, airframe=sc.airframe, survey_area=sc.area,
            patterns=tuple(sc.plan.patterns),
            flight_plan=tuple(leg_truth(leg, self.frame) for leg in flown),
            n_scans=self._scans, duration_s=float(last_t),
            world=sc.world.as_dict() if sc.world is not None else None)

    def position_xy(self) -> tuple[float, float, float]:
        """The true position now: x east, y north, h above home (m)."""
        ac = self._flight.ac
        return ac.x, ac.y, ac.h

    def trajectory(self) -> Trajectory:
        """The true flight so far (every step's record)."""
        return Trajectory.from_steps(self._records, list(self._flight.pilot.legs),
                                     self._flight.first_loiter_t(self._records[-1].t if self._records else 0.0))

    # --- the pilot and the link --------------------------------------------------------------------------------
    def set_mode(self, custom_mode: int) -> bool:
        """What SET_MODE / MAV_CMD_DO_SET_MODE do: `custom_mode` in the airframe's numbering (ArduPlane or
        ArduCopter). GUIDED, AUTO, LOITER and RTL are flown; False (nothing changes) for any other mode."""
        mode = M.internal(custom_mode, self.airframe)
        if mode is not None:
            self._speed = None
        fl, multi = self._flight, self.airframe == "multirotor"
        x, y, h = self.position_xy()
        lo, hi = alt_band(self.scenario.airframe)
        hold_h = min(hi, max(lo, h))
        if mode == MODE_GUIDED:
            fl.set_override(Guided(x, y, hold_h))
        elif mode == MODE_AUTO:
            fl.set_override(None)
            self._mode = None  # the plan's own modes again
            return True
        elif mode == MODE_LOITER:
            fl.set_override(Hover(x, y, hold_h) if multi else
                            Loiter(x, y, DEFAULT_LOITER_RADIUS_M, hold_h, math.inf), MODE_LOITER)
        elif mode == MODE_RTL:
            fl.set_override(Land(0.0, 0.0, 0.0) if multi else Guided(0.0, 0.0, hold_h), MODE_RTL)
        else:
            return False
        self._mode = mode
        return True

    def custom_mode_of(self, mode: int) -> int:
        """The simulator's (ArduPlane) mode number as this airframe's custom_mode."""
        return M.reported(mode, self.airframe)

    def set_speed(self, speed_mps: float) -> None:
        """MAV_CMD_DO_CHANGE_SPEED: fly guided targets at this speed until the mode changes (clamped to the
        airframe's limits by its guidance)."""
        self._speed = float(speed_mps)
        fl = self._flight
        if isinstance(fl.override, Guided):
            fl.override = dataclasses.replace(fl.override, speed_mps=self._speed)

    def command(self, cmd: GuidanceCommand) -> tuple[bool, str]:
        """A go-to (MISSION_ITEM_INT current=2 or DO_REPOSITION), as ArduPilot takes it: accepted only in GUIDED;
        the aircraft flies to the point (a fixed-wing then circles it at cmd.loiter_radius_m or its default, a
        multirotor hovers), its altitude clamped into the airframe's band, its speed into the airframe's limits."""
        if self.done:
            self.commands_rejected += 1
            return False, "the flight is over"
        if self.mode != MODE_GUIDED:
            self.commands_rejected += 1
            return False, f"not in GUIDED (mode {M.name(self.mode, self.airframe)})"
        x, y = self.frame.to_local([cmd.lat], [cmd.lon])
        speed = cmd.speed_mps if cmd.speed_mps else self._speed
        self._flight.set_override(Guided(float(x[0]), float(y[0]), float(cmd.rel_alt_m), float(cmd.loiter_radius_m),
                                         speed))
        self.commands_accepted += 1
        return True, "accepted"

    # --- one step ----------------------------------------------------------------------------------------------
    def step(self) -> StepOutput:
        """Advance one physics step: the state at its start, and what became due at that instant."""
        fl = self._flight
        i = fl.index
        if (self.guided_after_s is not None and not self._pilot_switched
                and i * DT_S >= self.guided_after_s - 1e-9):
            self._pilot_switched = True
            self.set_mode(M.reported(MODE_GUIDED, self.airframe))
        if (self.guided_until_s is not None and not self._pilot_took_back
                and i * DT_S >= self.guided_until_s - 1e-9):
            self._pilot_took_back = True
            if self.mode == MODE_GUIDED:
                self.set_mode(M.reported(MODE_LOITER, self.airframe))
        rec = fl.step()
        if rec is None:
            return StepOutput(self.t_ns, [], None, None)
        self._records.append(rec)
        self.t_ns = self.t0_ns + round(rec.t * 1e9)
        # the yaw as np.unwrap would see the whole series (attitude_at_scans interpolates the unwrapped yaw)
        yaw = np.float64(rec.yaw)
        if len(self._records) > 1:
            dd = yaw - np.float64(self._records[-2].yaw)
            ddmod = np.mod(dd + PI, TWO_PI) - PI
            if ddmod == -PI and dd > 0:
                ddmod = PI
            if not abs(dd) < PI:
                self._unwrap = self._unwrap + (ddmod - dd)
        yaw_up = yaw + self._unwrap if len(self._records) > 1 else yaw
        if i % self._read_every == 0:
            self._reads.append((rec.x, rec.y, rec.h, rec.roll, rec.pitch, float(yaw_up)))
        position = self._fix(i, rec) if i % self._fix_every == 0 else None
        samples: list[RssiSample] = []
        self.report_due = False
        if i > 0 and i % self._report_every == 0 and position is not None:
            samples = self._report(i // self._report_every, rec, yaw_up, position)
        autopilot = self._heartbeat(rec) if i % round(1.0 / DT_S) == 0 else None
        return StepOutput(self.t_ns, samples, position, autopilot)

    def _fix(self, i: int, rec: StepRecord) -> VehiclePosition:
        j = i // self._fix_every
        g = self._gps
        x = np.float64(rec.x) + g.ex[j]
        y = np.float64(rec.y) + g.ey[j]
        h = np.float64(rec.h) + g.ez[j]
        lat, lon = self.frame.to_geodetic(np.array([x]), np.array([y]))
        return VehiclePosition(
            t_ns=self.t_ns, vehicle=self.vehicle, lat=float(lat[0]), lon=float(lon[0]),
            alt_m=float(np.float64(self.scenario.home[2]) + h), rel_alt_m=float(h),
            vn_mps=float(np.float64(rec.vn) + g.dv[1][j]), ve_mps=float(np.float64(rec.ve) + g.dv[0][j]),
            vd_mps=float(-np.float64(rec.vu) + g.dv[2][j]),
            heading_deg=float(np.degrees(np.float64(rec.yaw)) % 360.0))

    def _report(self, k: int, rec: StepRecord, yaw_up: np.float64, at: VehiclePosition) -> list[RssiSample]:
        """Sensor window k (1-based: reads (k-1)*W .. k*W-1), reported with the fix of this instant."""
        w = self._per_window
        lo, hi = (k - 1) * w, k * w
        if hi > len(self._reads):
            return []
        cols = np.array(self._reads[lo:hi], dtype=float).T
        rx = ReceiverPoses(x=cols[0], y=cols[1], h=cols[2], roll=cols[3], pitch=cols[4], yaw=cols[5])
        model = self.scenario.sensor
        window = np.full((w, N_CHANNELS), -np.inf)
        for link, shadow, re_n, im_n, exp_n in self._links:
            p = received_power_of_draws(link, shadow, re_n[lo:hi], im_n[lo:hi], rx)
            window[:, link.channel] = S.add_noise_of_draws(p, model, exp_n[lo:hi])
        rssi = S.quantise(S.window_max(window, w), model)[0]
        rssi[[c for c in range(N_CHANNELS) if c not in self._used]] = np.nan
        if S.dropped(k * model.window_s, model):
            rssi[:] = np.nan
        self.report_due, self.last_rssi = True, rssi
        self._scans += 1
        yaw_w = (yaw_up + PI) % TWO_PI - PI
        roll_d, pitch_d, yaw_d = (float(v) for v in np.degrees(np.array([rec.roll, rec.pitch, yaw_w])))
        return [RssiSample(self.t_ns, self.vehicle, ch, at.lat, at.lon, at.alt_m, at.rel_alt_m, float(rssi[ch]),
                           roll_d, pitch_d, yaw_d)
                for ch in self._used if np.isfinite(rssi[ch])]

    def _heartbeat(self, rec: StepRecord) -> AutopilotState:
        mode = self._mode if self._mode is not None else int(rec.mode)
        armed = not self._flight.ac.landed
        return AutopilotState(
            t_ns=self.t_ns, vehicle=self.vehicle, autopilot=M.MAV_AUTOPILOT_ARDUPILOTMEGA,
            vehicle_type=M.mav_type(self.airframe), base_mode=M.base_mode(self.airframe, armed),
            custom_mode=M.reported(mode, self.airframe), mode=M.name(mode, self.airframe),
            guided=mode == MODE_GUIDED, armed=armed)


def samples_of(result: SimResult, vehicle: str = "v1") -> list[RssiSample]:
    """The batch path's samples of a flight, as ingest publishes them: one per scan and channel with a reading, in
    time then channel order, with the scan's position and the attitude at its time (degrees)."""
    s = result.scans
    att = np.degrees(result.attitude_at_scans())
    out = []
    for i in range(s.t_ns.size):
        for ch in np.flatnonzero(np.isfinite(s.rssi_dbm[i])):
            out.append(RssiSample(int(s.t_ns[i]), vehicle, int(ch), float(s.lat[i]), float(s.lon[i]),
                                  float(s.alt_m[i]), float(s.rel_alt_m[i]), float(s.rssi_dbm[i, ch]),
                                  float(att[i, 0]), float(att[i, 1]), float(att[i, 2])))
    return out


def positions_of(result: SimResult, vehicle: str = "v1") -> list[VehiclePosition]:
    """The batch path's GPS fixes as VehiclePosition messages."""
    f = result.fixes
    return [VehiclePosition(int(f.t_ns[i]), vehicle, float(f.lat[i]), float(f.lon[i]), float(f.alt_m[i]),
                            float(f.rel_alt_m[i]), float(f.vn[i]), float(f.ve[i]), float(f.vd[i]),
                            float(f.heading_deg[i])) for i in range(f.t_ns.size)]

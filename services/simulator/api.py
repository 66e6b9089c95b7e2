"""`simulate()`: a whole flight as arrays and a truth dict; pure (no I/O, no Zenoh), deterministic for a seed.

Time: the sim clock starts at the scenario's epoch (default 2024-05-01T09:00:00Z) with the aircraft on the runway.
Sensor window k covers [k-1, k) s and is reported at t = k s with the GPS fix of that instant, as the paper's
onboard computer marshals the latest fix with each report (so a report's position lags the reads by up to 1 s).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from rssiloc.services.runtime.geo.frame import LocalFrame
from rssiloc.services.simulator import sensor as S
from rssiloc.services.simulator.channel import ReceiverPoses, received_power_dbm, shadowing_for
from rssiloc.services.simulator.flight import FixedWingFlight, Trajectory, run_steps
from rssiloc.services.simulator.gps import Fixes, gps_fixes
from rssiloc.services.simulator.multirotor import Multirotor, MultirotorFlight
from rssiloc.services.simulator.plan import Leg, leg_dict
from rssiloc.services.simulator.scenarios import Scenario, Streams, build
from rssiloc.services.simulator.truth import LinkTruth, LoiterTruth, SimulationTruth

N_CHANNELS = 8  # RSSI_SCAN carries int16[8]
DT_S = 0.1  # physics step: the sensor's read rate, and 2 steps per 5 Hz GPS fix
VEHICLE_SYSID = 1

Array = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def iso_to_ns(iso: str) -> int:
    return int(datetime.fromisoformat(iso.replace("Z", "+00:00")).timestamp()) * 1_000_000_000


@dataclass
class Scans:
    """The sensor's 1 Hz reports; arrays (N,), rssi_dbm (N, 8) with NaN = no reading."""

    t_ns: IntArray
    lat: Array
    lon: Array
    alt_m: Array  # MSL
    rel_alt_m: Array  # above home
    rssi_dbm: Array


@dataclass
class GpsFixes:
    """The 5 Hz GPS fixes; arrays (F,). Velocities NED m/s; heading = yaw, degrees from north."""

    t_ns: IntArray
    lat: Array
    lon: Array
    alt_m: Array
    rel_alt_m: Array
    vn: Array
    ve: Array
    vd: Array
    heading_deg: Array


@dataclass
class Attitude:
    """Attitude and mode at every physics step (10 Hz); arrays (S,). Angles rad, rates rad/s."""

    t_ns: IntArray
    roll: Array
    pitch: Array
    yaw: Array
    rollspeed: Array
    pitchspeed: Array
    yawspeed: Array
    mode: IntArray  # ArduPlane custom_mode
    airspeed: Array  # m/s
    groundspeed: Array  # m/s
    airborne: npt.NDArray[np.bool_]


@dataclass
class SimResult:
    """A simulated flight: the sensor's reports, the GPS fixes, the attitude, its typed truth (`truth`: the same as
    the `--truth` JSON document), the true trajectory (local frame, for tests and plots) and the scenario flown."""

    scans: Scans
    fixes: GpsFixes
    attitude: Attitude
    sim_truth: SimulationTruth
    trajectory: Trajectory
    scenario: Scenario

    @cached_property
    def truth(self) -> dict[str, Any]:
        """The truth as the `--truth` JSON document (SimulationTruth.as_dict)."""
        return self.sim_truth.as_dict()

    def attitude_at_scans(self) -> npt.NDArray[np.float64]:
        """(S, 3) roll, pitch, yaw radians (yaw -pi..pi, as ATTITUDE sends it) at each scan's time: the attitude
        ingest attaches to the scan's samples (interpolated between the 10 Hz physics steps)."""
        a, t = self.attitude, self.scans.t_ns.astype(np.float64)
        at = a.t_ns.astype(np.float64)
        yaw = np.unwrap(a.yaw)
        out = np.column_stack([np.interp(t, at, v) for v in (a.roll, a.pitch, yaw)])
        out[:, 2] = (out[:, 2] + np.pi) % (2 * np.pi) - np.pi
        return out

    def write_csv(self, path: str | Path) -> int:
        """The offline contract `time_s,lat,lon,alt_m,channel,rssi_dbm,roll_deg,pitch_deg,yaw_deg` (alt_m above home),
        one row per scan and channel with a reading, in time then channel order; returns the number of rows."""
        s = self.scans
        scan_i, chan = np.nonzero(np.isfinite(s.rssi_dbm))
        att = np.degrees(self.attitude_at_scans()[scan_i])
        rows = np.column_stack([
            s.t_ns[scan_i] / 1e9, s.lat[scan_i], s.lon[scan_i], s.rel_alt_m[scan_i], chan,
            s.rssi_dbm[scan_i, chan], att,
        ])
        np.savetxt(path, rows, fmt=["%.3f", "%.7f", "%.7f", "%.2f", "%d", "%.1f", "%.2f", "%.2f", "%.2f"],
                   delimiter=",", header="time_s,lat,lon,alt_m,channel,rssi_dbm,roll_deg,pitch_deg,yaw_deg",
                   comments="")
        return int(rows.shape[0])


def flight_of(sc: Scenario, rng: np.random.Generator, duration_s: float | None
              ) -> FixedWingFlight | MultirotorFlight:
    """The step-by-step flight of `sc`'s airframe (fixed-wing or multirotor), its gusts drawn from `rng`."""
    if isinstance(sc.airframe, Multirotor):
        return MultirotorFlight(sc.plan, sc.airframe, sc.wind, rng, DT_S, duration_s)
    return FixedWingFlight(sc.plan, sc.airframe, sc.wind, rng, DT_S, duration_s)


def leg_truth(leg: Leg, frame: LocalFrame) -> dict[str, Any]:
    d: dict[str, Any] = leg_dict(leg)
    if "x" in d:
        lat, lon = frame.to_geodetic([d.pop("x")], [d.pop("y")])
        d["lat"], d["lon"] = float(lat[0]), float(lon[0])
    return d


def simulate(scenario: str | Scenario, seed: int = 0, duration_s: float | None = None, *, t0_ns: int | None = None
             ) -> SimResult:
    """Fly scenario `scenario` (a name, or a Scenario built with `seed` and then altered, for ablations) with
    `seed` for at most `duration_s` sim seconds (default: the scenario's time budget, else the whole plan)."""
    sc = build(scenario, seed) if isinstance(scenario, str) else scenario
    st = Streams.from_seed(seed)
    t0 = iso_to_ns(sc.t0_iso) if t0_ns is None else int(t0_ns)
    frame = LocalFrame(sc.home[0], sc.home[1])

    if duration_s is None:
        duration_s = sc.time_budget_s
    traj = run_steps(flight_of(sc, st.flight, duration_s))
    fixes = fixes_of(gps_fixes(traj, sc.gps, st.gps, DT_S), frame, sc.home[2], t0)
    rssi = window_reports(sc, traj, st)
    scans = scans_of(fixes, rssi, round(sc.gps.rate_hz / sc.sensor.rate_hz))
    truth = truth_of(sc, int(seed), t0, traj, frame, int(scans.t_ns.size))
    return SimResult(scans=scans, fixes=fixes, attitude=attitude_of(traj, t0), sim_truth=truth, trajectory=traj,
                     scenario=sc)


def fixes_of(fx: Fixes, frame: LocalFrame, home_alt: float, t0: int) -> GpsFixes:
    """The GPS fixes (local frame, s since start) as sent: geodetic, MSL and above home, on the clock from t0 ns."""
    fix_lat, fix_lon = frame.to_geodetic(fx.x, fx.y)
    fix_t_ns = t0 + np.round(fx.t * 1e9).astype(np.int64)
    return GpsFixes(t_ns=fix_t_ns, lat=fix_lat, lon=fix_lon, alt_m=home_alt + fx.h, rel_alt_m=fx.h, vn=fx.vn,
                    ve=fx.ve, vd=fx.vd, heading_deg=fx.heading_deg)


def window_reports(sc: Scenario, traj: Trajectory, st: Streams) -> Array:
    """(K, 8) dBm: the sensor's raw reads at every physics step (10 Hz, fading and noise from `st.fading`), then
    each window's maximum per channel, quantised; NaN for a channel no link uses and for a window a dropout hides."""
    model = sc.sensor
    per_window = round(model.read_hz * model.window_s)
    read_every = max(1, round(1.0 / (model.read_hz * DT_S)))
    r = np.arange(0, traj.t.size, read_every)
    reads = np.full((r.size, N_CHANNELS), -np.inf)
    at_reads = ReceiverPoses(x=traj.x[r], y=traj.y[r], h=traj.h[r], roll=traj.roll[r], pitch=traj.pitch[r],
                             yaw=traj.yaw[r])
    for link in sc.links:
        shadow = shadowing_for(link, st.shadowing)
        p = received_power_dbm(link, shadow, st.fading, at_reads)
        reads[:, link.channel] = S.add_noise(p, model, st.fading)
    unused = np.ones(N_CHANNELS, dtype=bool)
    unused[[link.channel for link in sc.links]] = False
    maxima = S.window_max(reads, per_window)
    rssi = S.quantise(maxima, model)
    rssi[:, unused] = np.nan
    rssi[S.dropped(np.arange(1, rssi.shape[0] + 1) * model.window_s, model)] = np.nan
    return rssi


def scans_of(fixes: GpsFixes, rssi: Array, fixes_per_report: int) -> Scans:
    """Report k (1-based) of `rssi` (K, 8) at t = k windows, with the fix of that instant; reports past the last
    fix are dropped."""
    fix_idx = np.arange(1, rssi.shape[0] + 1) * fixes_per_report
    keep = fix_idx < fixes.t_ns.size
    fix_idx, rssi = fix_idx[keep], rssi[keep]
    return Scans(t_ns=fixes.t_ns[fix_idx], lat=fixes.lat[fix_idx], lon=fixes.lon[fix_idx],
                 alt_m=fixes.alt_m[fix_idx], rel_alt_m=fixes.rel_alt_m[fix_idx].copy(), rssi_dbm=rssi)


def attitude_of(traj: Trajectory, t0: int) -> Attitude:
    """The attitude, mode and speeds at every physics step, on the clock from t0 ns; body rates by differences."""
    grad_t = np.gradient(traj.t) if traj.t.size > 1 else np.ones(1)
    return Attitude(
        t_ns=t0 + np.round(traj.t * 1e9).astype(np.int64), roll=traj.roll, pitch=traj.pitch, yaw=traj.yaw,
        rollspeed=np.gradient(traj.roll) / grad_t if traj.t.size > 1 else np.zeros(1),
        pitchspeed=np.gradient(traj.pitch) / grad_t if traj.t.size > 1 else np.zeros(1),
        yawspeed=traj.yaw_rate, mode=traj.mode, airspeed=traj.airspeed, groundspeed=np.hypot(traj.ve, traj.vn),
        airborne=traj.airborne)


def truth_of(sc: Scenario, seed: int, t0: int, traj: Trajectory, frame: LocalFrame, n_scans: int
             ) -> SimulationTruth:
    """What the flight of `sc` with `seed` really was (the `--truth` document), its clock starting at t0 ns."""
    home_alt = sc.home[2]
    lo_start, lo_end = traj.first_loiter_t
    first = sc.plan.first_loiter
    lo_lat, lo_lon = frame.to_geodetic([first.x], [first.y])
    return SimulationTruth(
        scenario=sc.name, seed=seed, vehicle_sysid=VEHICLE_SYSID, t0_ns=int(t0),
        home=(sc.home[0], sc.home[1], home_alt),
        transmitters=tuple(LinkTruth.of(link, frame) for link in sc.targets), beacon=LinkTruth.of(sc.beacon, frame),
        loiter=LoiterTruth(float(lo_lat[0]), float(lo_lon[0]), first.radius_m, first.alt_m, first.turns,
                           None if np.isnan(lo_start) else int(t0 + round(lo_start * 1e9)),
                           None if np.isnan(lo_end) else int(t0 + round(lo_end * 1e9))),
        sensor=sc.sensor, gps=sc.gps, wind=sc.wind, airframe=sc.airframe, survey_area=sc.area,
        patterns=tuple(sc.plan.patterns), flight_plan=tuple(leg_truth(leg, frame) for leg in traj.legs),
        n_scans=n_scans, duration_s=float(traj.t[-1]),
        world=sc.world.as_dict() if sc.world is not None else None,
    )

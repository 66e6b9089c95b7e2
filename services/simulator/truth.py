"""The ground truth of a simulated flight, typed from `simulate()` to the `--truth` file and the bus.

`SimulationTruth.as_dict()` is the `--truth` JSON (`json.dumps(..., indent=1)`: benches, tests and `rssiloc report`
read it, so its keys, order and values are a format, pinned by tests/unit/test_simulator_pinned.py);
`SimulationTruth.message(vehicle)` is the SimTruth message of `rssiloc/{vehicle}/truth`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from rssiloc.schemas.messages import SimTruth, TransmitterTruth
from rssiloc.services.runtime.geo.frame import LocalFrame
from rssiloc.services.simulator.channel import Link
from rssiloc.services.simulator.flight import Airframe, Wind
from rssiloc.services.simulator.gps import GpsModel
from rssiloc.services.simulator.multirotor import Multirotor
from rssiloc.services.simulator.sensor import SensorModel


@dataclass(frozen=True)
class PatchTruth:
    """An NLOS patch: centre lat/lon degrees, radius m, extra loss dB."""

    lat: float
    lon: float
    radius_m: float
    loss_db: float


@dataclass(frozen=True)
class LinkTruth:
    """A transmitter (target or beacon) and its channel: position degrees / m above home, path loss P0 dBm at d0 m
    with exponent n, shadowing sigma dB and correlation m, fading, frequency Hz, transmit power dBm, NLOS patches."""

    channel: int
    lat: float
    lon: float
    height_m: float
    p0_dbm: float
    d0_m: float
    n: float
    sigma_db: float
    shadowing_corr_m: float
    fading: str
    k_factor: float
    freq_hz: float
    pt_dbm: float
    antenna_pattern: bool
    nlos_patches: tuple[PatchTruth, ...]
    role: str

    @classmethod
    def of(cls, link: Link, frame: LocalFrame) -> LinkTruth:
        lat, lon = frame.to_geodetic([link.x], [link.y])
        patches = []
        for px, py, radius, loss in link.nlos_patches:
            plat, plon = frame.to_geodetic([px], [py])
            patches.append(PatchTruth(float(plat[0]), float(plon[0]), radius, loss))
        return cls(link.channel, float(lat[0]), float(lon[0]), link.height_m, round(link.p0_dbm, 3), link.d0_m,
                   round(link.n, 4), link.sigma_db, link.shadowing_corr_m, link.fading, link.k_factor, link.freq_hz,
                   round(link.pt_dbm, 3), link.antenna_pattern, tuple(patches), link.role)

    def as_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["nlos_patches"] = [dataclasses.asdict(p) for p in self.nlos_patches]
        return d

    def message(self) -> TransmitterTruth:
        return TransmitterTruth(int(self.channel), self.role, float(self.lat), float(self.lon), float(self.height_m),
                                float(self.p0_dbm), float(self.d0_m), float(self.n), float(self.sigma_db))


@dataclass(frozen=True)
class LoiterTruth:
    """The first loiter (the calibration circle): centre degrees, radius m, altitude m above home, turns, and when
    the aircraft was on it (UNIX ns; None: never)."""

    lat: float
    lon: float
    radius_m: float
    alt_m: float
    turns: float
    t_start_ns: int | None
    t_end_ns: int | None


@dataclass(frozen=True)
class SimulationTruth:
    """Everything a flight was made of: scenario and seed, the clock's start (UNIX ns), home (lat, lon degrees, MSL
    m), the transmitters and the beacon, the first loiter, the sensor, GPS, wind and airframe models, the survey
    area (x, y, half side m), the patterns flown, the legs as flown (JSON-ready: lat/lon instead of x/y), the number
    of scans and the flight's duration s."""

    scenario: str
    seed: int
    vehicle_sysid: int
    t0_ns: int
    home: tuple[float, float, float]
    transmitters: tuple[LinkTruth, ...]
    beacon: LinkTruth
    loiter: LoiterTruth
    sensor: SensorModel
    gps: GpsModel
    wind: Wind
    airframe: Airframe | Multirotor
    survey_area: tuple[float, float, float]
    patterns: tuple[str, ...]
    flight_plan: tuple[dict[str, Any], ...]
    n_scans: int
    duration_s: float
    world: dict[str, Any] | None = None  # the world family's parameters (worlds.World.as_dict), None: the scenario's

    def as_dict(self) -> dict[str, Any]:
        """The `--truth` JSON document."""
        s = self.sensor
        return {
            "scenario": self.scenario, "seed": self.seed, "vehicle_sysid": self.vehicle_sysid, "t0_ns": self.t0_ns,
            "home": {"lat": self.home[0], "lon": self.home[1], "alt_m": self.home[2]},
            "transmitters": [t.as_dict() for t in self.transmitters],
            "beacon": self.beacon.as_dict(),
            "loiter": dataclasses.asdict(self.loiter),
            "sensor": {"floor_dbm": s.floor_dbm, "ceiling_dbm": s.ceiling_dbm, "step_db": s.step_db,
                       "window_s": s.window_s, "rate_hz": s.rate_hz, "read_hz": s.read_hz, "noise_dbm": s.noise_dbm},
            "gps": dataclasses.asdict(self.gps),
            "wind": dataclasses.asdict(self.wind),
            "airframe": dataclasses.asdict(self.airframe),
            "survey_area": {"x_m": self.survey_area[0], "y_m": self.survey_area[1],
                            "half_side_m": self.survey_area[2]},
            "patterns": list(self.patterns),
            "flight_plan": [dict(leg) for leg in self.flight_plan],
            "n_scans": self.n_scans,
            "duration_s": self.duration_s,
            **({"world": self.world} if self.world is not None else {}),
        }

    def message(self, vehicle: str) -> SimTruth:
        """The SimTruth message of the bus: the targets, then the beacon."""
        lo = self.loiter
        return SimTruth(
            t_ns=int(self.t0_ns), vehicle=vehicle, scenario=str(self.scenario), seed=int(self.seed),
            transmitters=(*(t.message() for t in self.transmitters), self.beacon.message()),
            loiter_lat=lo.lat, loiter_lon=lo.lon, loiter_radius_m=lo.radius_m,
            loiter_t_start_ns=lo.t_start_ns, loiter_t_end_ns=lo.t_end_ns,
        )

"""The messages of rssiloc, as frozen dataclasses.

Every message carries `t_ns`: UNIX epoch nanoseconds of the SOURCE (GPS/MAVLink time), never the receiver's wall
clock, so that a replay reproduces a live run. Units are SI unless the field name carries them. Schemas only grow:
a new field must have a default; a breaking change is a new message name.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from rssiloc.schemas.validation import decode, encode, jsonschema_of

ID_PATTERN = r"[A-Za-z0-9_\-]{1,64}"  # a single key chunk: no '/', no wildcards
MAX_CHANNEL = 255
# 2100-01-01T00:00:00Z: later than any flight this software will log, and far inside int64 (2^63 ns is 2262), so
# every consumer (numpy int64 arrays, MCAP's uint64 times, differences of two times) can take any valid t_ns.
T_NS_MAX = 4_102_444_800 * 10**9


def meta(doc: str, **kw: Any) -> Any:
    """A dataclass field with a description and validation bounds (min, max, pattern, length)."""
    default = kw.pop("default", dataclasses.MISSING)
    return dataclasses.field(default=default, metadata={"doc": doc, **kw})


T_NS = "source time, UNIX epoch nanoseconds (GPS/MAVLink time, not the receiver's clock)"


@dataclass(frozen=True, slots=True)
class RssiSample:
    """One RSSI reading of one channel at one vehicle position."""

    t_ns: int = meta(T_NS, min=0, max=T_NS_MAX)
    vehicle: str = meta("vehicle id", pattern=ID_PATTERN)
    channel: int = meta("receiver channel index", min=0, max=MAX_CHANNEL)
    lat: float = meta("latitude, degrees WGS84", min=-90.0, max=90.0)
    lon: float = meta("longitude, degrees WGS84", min=-180.0, max=180.0)
    alt_m: float = meta("altitude above mean sea level, m", min=-1000.0, max=20000.0)
    rel_alt_m: float = meta("altitude above home, m", min=-1000.0, max=20000.0)
    rssi_dbm: float = meta("received signal strength, dBm", min=-200.0, max=50.0)
    # the aircraft's attitude at t_ns (MAVLink ATTITUDE, interpolated); null when unknown. The estimator uses it for
    # the receive antenna's pattern.
    roll_deg: float | None = meta("roll, degrees, right wing down positive; null when unknown", default=None,
                                  min=-180.0, max=180.0)
    pitch_deg: float | None = meta("pitch, degrees, nose up positive; null when unknown", default=None,
                                   min=-90.0, max=90.0)
    yaw_deg: float | None = meta("yaw, degrees from north; null when unknown", default=None, min=-180.0, max=360.0)


@dataclass(frozen=True, slots=True)
class VehiclePosition:
    """A position fix of a vehicle (GLOBAL_POSITION_INT)."""

    t_ns: int = meta(T_NS, min=0, max=T_NS_MAX)
    vehicle: str = meta("vehicle id", pattern=ID_PATTERN)
    lat: float = meta("latitude, degrees WGS84", min=-90.0, max=90.0)
    lon: float = meta("longitude, degrees WGS84", min=-180.0, max=180.0)
    alt_m: float = meta("altitude above mean sea level, m", min=-1000.0, max=20000.0)
    rel_alt_m: float = meta("altitude above home, m", min=-1000.0, max=20000.0)
    vn_mps: float = meta("velocity north, m/s", default=0.0)
    ve_mps: float = meta("velocity east, m/s", default=0.0)
    vd_mps: float = meta("velocity down, m/s", default=0.0)
    heading_deg: float | None = meta("heading, degrees from north; null when unknown", default=None, min=0, max=360)


@dataclass(frozen=True, slots=True)
class Calibration:
    """Log-distance path-loss parameters of one channel: P_r(d) = p0_dbm - 10 n log10(d / d0_m) + X, X ~ N(0, sigma)."""

    t_ns: int = meta(T_NS, min=0, max=T_NS_MAX)
    vehicle: str = meta("vehicle id", pattern=ID_PATTERN)
    channel: int = meta("receiver channel index", min=0, max=MAX_CHANNEL)
    p0_dbm: float = meta("received power at the reference distance d0_m, dBm", min=-200.0, max=50.0)
    d0_m: float = meta("reference distance, m", min=0.001, max=1.0e6)
    n: float = meta("path-loss exponent", min=0.5, max=10.0)
    sigma_db: float = meta("standard deviation of the shadowing, dB", min=0.0, max=100.0)
    n_samples: int = meta("samples the fit used (0 for a calibration entered by hand)", min=0)
    source: str = meta("how it was obtained: first-loiter, manual, prior, self", pattern=ID_PATTERN)
    p0_se_db: float | None = meta("standard error of p0_dbm, dB", default=None, min=0.0)
    n_se: float | None = meta("standard error of n", default=None, min=0.0)
    n_from_prior: bool = meta("n was taken from the configured prior, not fitted", default=False)


@dataclass(frozen=True, slots=True)
class Estimate:
    """A transmitter position estimate of one channel, by one method, at one site (onboard, gcs, ...)."""

    t_ns: int = meta("source time of the newest sample used, UNIX epoch ns", min=0, max=T_NS_MAX)
    vehicle: str = meta("vehicle id (or fused group id)", pattern=ID_PATTERN)
    channel: int = meta("receiver channel index", min=0, max=MAX_CHANNEL)
    site: str = meta("where the estimator runs: onboard, gcs, ...", pattern=ID_PATTERN)
    method: str = meta("estimator method name: svd, paper, ...", pattern=ID_PATTERN)
    lat: float = meta("estimated latitude, degrees WGS84", min=-90.0, max=90.0)
    lon: float = meta("estimated longitude, degrees WGS84", min=-180.0, max=180.0)
    n_samples: int = meta("samples available to this estimate", min=0)
    iteration: int = meta("iteration number (one per `every` samples), from 1", default=0, min=0)
    iteration_error: float | None = meta("the method's residual norm for this iteration", default=None, min=0.0)
    n_nodes: int = meta("reference nodes in the solved system", default=0, min=0)
    p0_dbm: float | None = meta("P0 used, dBm", default=None)
    d0_m: float | None = meta("d0 used, m", default=None)
    n: float | None = meta("path-loss exponent used", default=None)
    compute_ms: float | None = meta("wall time this estimate took to compute, ms", default=None, min=0.0)
    calibration_source: str | None = meta("source of the calibration used", default=None)
    cov_ee_m2: float | None = meta("position covariance, east-east, m^2 (local east/north at the estimate)",
                                   default=None, min=0.0)
    cov_en_m2: float | None = meta("position covariance, east-north, m^2", default=None)
    cov_nn_m2: float | None = meta("position covariance, north-north, m^2", default=None, min=0.0)
    radius95_m: float | None = meta("radius of the circle about the estimate holding the truth with 95% "
                                    "probability, m", default=None, min=0.0)
    ambiguous: bool = meta("the samples cannot tell the estimate from its mirror across their principal line (a "
                           "straight or short track): the mirror fits as well, and radius95_m and the covariance "
                           "hold both", default=False)
    mirror_lat: float | None = meta("latitude of the mirror candidate when ambiguous, degrees WGS84", default=None,
                                    min=-90.0, max=90.0)
    mirror_lon: float | None = meta("longitude of the mirror candidate when ambiguous, degrees WGS84", default=None,
                                    min=-180.0, max=180.0)


@dataclass(frozen=True, slots=True)
class ServiceStatus:
    """Periodic counters of a service (received, published, rejected by reason)."""

    t_ns: int = meta("source time of the newest message handled (0 before any), UNIX epoch ns", min=0, max=T_NS_MAX)
    vehicle: str = meta("vehicle id", pattern=ID_PATTERN)
    service: str = meta("service name", pattern=ID_PATTERN)
    instance: str = meta("service instance id", pattern=ID_PATTERN)
    counters: dict[str, int] = meta("counter name -> count")
    version: str | None = meta("the service's rssiloc version (null from services before it was sent)", default=None)


@dataclass(frozen=True, slots=True)
class TransmitterTruth:
    """A simulated transmitter: where it is and the channel the simulator gave it."""

    channel: int = meta("receiver channel index", min=0, max=MAX_CHANNEL)
    role: str = meta("target or beacon (the known-position reference for calibration)", pattern=ID_PATTERN)
    lat: float = meta("latitude, degrees WGS84", min=-90.0, max=90.0)
    lon: float = meta("longitude, degrees WGS84", min=-180.0, max=180.0)
    height_m: float = meta("antenna height above home, m")
    p0_dbm: float = meta("mean received power at d0_m, dBm", min=-200.0, max=50.0)
    d0_m: float = meta("reference distance, m", min=0.001)
    n: float = meta("path-loss exponent", min=0.5, max=10.0)
    sigma_db: float = meta("shadowing standard deviation, dB", min=0.0)


@dataclass(frozen=True, slots=True)
class SimTruth:
    """The ground truth of a simulated flight, published by the simulator so recordings carry it."""

    t_ns: int = meta("source time of the flight's start, UNIX epoch ns", min=0, max=T_NS_MAX)
    vehicle: str = meta("vehicle id", pattern=ID_PATTERN)
    scenario: str = meta("scenario name", pattern=ID_PATTERN)
    seed: int = meta("simulation seed")
    transmitters: tuple[TransmitterTruth, ...] = meta("targets and the beacon")
    loiter_lat: float | None = meta("first loiter centre latitude", default=None, min=-90.0, max=90.0)
    loiter_lon: float | None = meta("first loiter centre longitude", default=None, min=-180.0, max=180.0)
    loiter_radius_m: float | None = meta("first loiter radius, m", default=None, min=0.0)
    loiter_t_start_ns: int | None = meta("first loiter start, UNIX epoch ns", default=None, min=0, max=T_NS_MAX)
    loiter_t_end_ns: int | None = meta("first loiter end, UNIX epoch ns", default=None, min=0, max=T_NS_MAX)


MESSAGES: tuple[type, ...] = (RssiSample, VehiclePosition, Calibration, Estimate, ServiceStatus, SimTruth)
BY_NAME: dict[str, type] = {cls.__name__: cls for cls in MESSAGES}

__all__ = [
    "BY_NAME",
    "MESSAGES",
    "T_NS_MAX",
    "Calibration",
    "Estimate",
    "RssiSample",
    "ServiceStatus",
    "SimTruth",
    "TransmitterTruth",
    "VehiclePosition",
    "decode",
    "encode",
    "jsonschema_of",
]

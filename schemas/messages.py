"""The messages of rssiloc, as frozen msgspec Structs (the codec and the JSON Schema: `schemas/validation.py`).

Every message carries `t_ns`: UNIX epoch nanoseconds of the SOURCE (GPS/MAVLink time), never the receiver's wall
clock, so that a replay reproduces a live run. Units are SI unless the field name carries them. Schemas only grow:
a new field must have a default; a breaking change is a new message name.

A field's bounds, pattern and description live in `Annotated[..., Meta(...)]`, so mypy sees the plain type and a
missing required field is a type error (`RssiSample()` fails mypy: msgspec.Struct is a dataclass_transform). Build
messages by keyword or position as before; `msgspec.structs.replace` / `asdict` / `fields` replace the dataclasses
functions. Integer fields take JSON integer literals only (3, never 3.0); number fields take any JSON number.
"""

from __future__ import annotations

from typing import Annotated, ClassVar

from msgspec import Meta, Struct

from rssiloc.schemas.validation import INT64_MAX, INT64_MIN, decode, encode, jsonschema_of

ID_PATTERN = r"[A-Za-z0-9_\-]{1,64}"  # a single key chunk: no '/', no wildcards
MAX_CHANNEL = 255
# 2100-01-01T00:00:00Z: later than any flight this software will log, and far inside int64 (2^63 ns is 2262), so
# every consumer (numpy int64 arrays, MCAP's uint64 times, differences of two times) can take any valid t_ns.
T_NS_MAX = 4_102_444_800 * 10**9


def doc(text: str) -> Meta:
    """A field's description (in the JSON Schema)."""
    return Meta(description=text)


# msgspec matches `pattern` with re.search, where `$` also matches before a trailing newline ("v1\n" would pass
# ^..$): \A..\Z is exact; jsonschema_of writes it as ^..$, the ECMA-262 form of the same rule.
Id = Annotated[str, Meta(pattern=rf"\A{ID_PATTERN}\Z")]
TNs = Annotated[int, Meta(ge=0, le=T_NS_MAX)]
Channel = Annotated[int, Meta(ge=0, le=MAX_CHANNEL)]
Count = Annotated[int, Meta(ge=0, le=INT64_MAX)]
Int64 = Annotated[int, Meta(ge=INT64_MIN, le=INT64_MAX)]  # every integer fits int64 (numpy, MCAP)
Lat = Annotated[float, Meta(ge=-90.0, le=90.0)]
Lon = Annotated[float, Meta(ge=-180.0, le=180.0)]
Alt = Annotated[float, Meta(ge=-1000.0, le=20000.0)]
Dbm = Annotated[float, Meta(ge=-200.0, le=50.0)]
NonNeg = Annotated[float, Meta(ge=0.0)]
Probability = Annotated[float, Meta(ge=0.0, le=1.0)]
Text = Annotated[str, Meta(max_length=256)]  # a human-readable reason
Hex256 = Annotated[str, Meta(pattern=r"\A[0-9a-f]{64}\Z")]  # 32 bytes in lowercase hex (an HMAC-SHA256 tag)

T_NS = "source time, UNIX epoch nanoseconds (GPS/MAVLink time, not the receiver's clock)"


class _Message(Struct, frozen=True, forbid_unknown_fields=True, omit_defaults=False):
    """Common config: immutable (and hashable), unknown fields rejected, every field written (None as null) except
    the fields a message gained after it first shipped (its ADDED_FIELDS, last), left out while all are null.
    msgspec passes it on to subclasses; mypy needs `frozen=True` repeated on each to see them as frozen."""


class RssiSample(_Message, frozen=True):
    """One RSSI reading of one channel at one vehicle position."""

    t_ns: Annotated[TNs, doc(T_NS)]
    vehicle: Annotated[Id, doc("vehicle id")]
    channel: Annotated[Channel, doc("receiver channel index")]
    lat: Annotated[Lat, doc("latitude, degrees WGS84")]
    lon: Annotated[Lon, doc("longitude, degrees WGS84")]
    alt_m: Annotated[Alt, doc("altitude above mean sea level, m")]
    rel_alt_m: Annotated[Alt, doc("altitude above home, m")]
    rssi_dbm: Annotated[Dbm, doc("received signal strength, dBm")]
    # the aircraft's attitude at t_ns (MAVLink ATTITUDE, interpolated); null when unknown. The estimator uses it for
    # the receive antenna's pattern.
    roll_deg: Annotated[Annotated[float, Meta(ge=-180.0, le=180.0)] | None,
                        doc("roll, degrees, right wing down positive; null when unknown")] = None
    pitch_deg: Annotated[Annotated[float, Meta(ge=-90.0, le=90.0)] | None,
                         doc("pitch, degrees, nose up positive; null when unknown")] = None
    yaw_deg: Annotated[Annotated[float, Meta(ge=-180.0, le=360.0)] | None,
                       doc("yaw, degrees from north; null when unknown")] = None


class VehiclePosition(_Message, frozen=True):
    """A position fix of a vehicle (GLOBAL_POSITION_INT)."""

    t_ns: Annotated[TNs, doc(T_NS)]
    vehicle: Annotated[Id, doc("vehicle id")]
    lat: Annotated[Lat, doc("latitude, degrees WGS84")]
    lon: Annotated[Lon, doc("longitude, degrees WGS84")]
    alt_m: Annotated[Alt, doc("altitude above mean sea level, m")]
    rel_alt_m: Annotated[Alt, doc("altitude above home, m")]
    vn_mps: Annotated[float, doc("velocity north, m/s")] = 0.0
    ve_mps: Annotated[float, doc("velocity east, m/s")] = 0.0
    vd_mps: Annotated[float, doc("velocity down, m/s")] = 0.0
    heading_deg: Annotated[Annotated[float, Meta(ge=0, le=360)] | None,
                           doc("heading, degrees from north; null when unknown")] = None


class Calibration(_Message, frozen=True):
    """Log-distance path-loss parameters of one channel: P_r(d) = p0_dbm - 10 n log10(d / d0_m) + X, X ~ N(0, sigma)."""

    t_ns: Annotated[TNs, doc(T_NS)]
    vehicle: Annotated[Id, doc("vehicle id")]
    channel: Annotated[Channel, doc("receiver channel index")]
    p0_dbm: Annotated[Dbm, doc("received power at the reference distance d0_m, dBm")]
    d0_m: Annotated[float, Meta(ge=0.001, le=1.0e6), doc("reference distance, m")]
    n: Annotated[float, Meta(ge=0.5, le=10.0), doc("path-loss exponent")]
    sigma_db: Annotated[float, Meta(ge=0.0, le=100.0), doc("standard deviation of the shadowing, dB")]
    n_samples: Annotated[Count, doc("samples the fit used (0 for a calibration entered by hand)")]
    source: Annotated[Id, doc("how it was obtained: first-loiter, manual, prior, self")]
    p0_se_db: Annotated[NonNeg | None, doc("standard error of p0_dbm, dB")] = None
    n_se: Annotated[NonNeg | None, doc("standard error of n")] = None
    n_from_prior: Annotated[bool, doc("n was taken from the configured prior, not fitted")] = False


MAX_REGION_PLACES = 8  # an Estimate's region_places at most (ml sends up to 4)


class RegionPlace(_Message, frozen=True):
    """One part of an estimate's 95% region: where it is, how likely, how wide."""

    lat: Annotated[Lat, doc("latitude of the part's centre of mass, degrees WGS84")]
    lon: Annotated[Lon, doc("longitude of the part's centre of mass, degrees WGS84")]
    mass: Annotated[Probability, doc("posterior probability that the transmitter is in this part, 0-1")]
    radius_m: Annotated[NonNeg, doc("radius of the circle about the centre holding 95% of the part's probability, m")]


class Estimate(_Message, frozen=True):
    """A transmitter position estimate of one channel, by one method, at one site (onboard, gcs, ...)."""

    ADDED_FIELDS: ClassVar[tuple[str, ...]] = ("region_area_m2", "region_pieces", "region_top_mass",
                                               "shadowing_corr_m", "region_places")

    t_ns: Annotated[TNs, doc("source time of the newest sample used, UNIX epoch ns")]
    vehicle: Annotated[Id, doc("vehicle id (or fused group id)")]
    channel: Annotated[Channel, doc("receiver channel index")]
    site: Annotated[Id, doc("where the estimator runs: onboard, gcs, ...")]
    method: Annotated[Id, doc("estimator method name: svd, paper, ...")]
    lat: Annotated[Lat, doc("estimated latitude, degrees WGS84")]
    lon: Annotated[Lon, doc("estimated longitude, degrees WGS84")]
    n_samples: Annotated[Count, doc("samples available to this estimate")]
    iteration: Annotated[Count, doc("iteration number (one per `every` samples), from 1")] = 0
    iteration_error: Annotated[NonNeg | None, doc("the method's residual norm for this iteration")] = None
    n_nodes: Annotated[Count, doc("reference nodes in the solved system")] = 0
    p0_dbm: Annotated[float | None, doc("P0 used, dBm")] = None
    d0_m: Annotated[float | None, doc("d0 used, m")] = None
    n: Annotated[float | None, doc("path-loss exponent used")] = None
    compute_ms: Annotated[NonNeg | None, doc("wall time this estimate took to compute, ms")] = None
    calibration_source: Annotated[str | None, doc("source of the calibration used")] = None
    cov_ee_m2: Annotated[NonNeg | None,
                         doc("position covariance, east-east, m^2 (local east/north at the estimate)")] = None
    cov_en_m2: Annotated[float | None, doc("position covariance, east-north, m^2")] = None
    cov_nn_m2: Annotated[NonNeg | None, doc("position covariance, north-north, m^2")] = None
    radius95_m: Annotated[NonNeg | None, doc("radius of the circle about the estimate holding the truth with 95% "
                                             "probability, m")] = None
    ambiguous: Annotated[bool, doc("the samples cannot tell the estimate from its mirror across their principal line "
                                   "(a straight or short track): the mirror fits as well, and radius95_m and the "
                                   "covariance hold both")] = False
    mirror_lat: Annotated[Lat | None, doc("latitude of the mirror candidate when ambiguous, degrees WGS84")] = None
    mirror_lon: Annotated[Lon | None, doc("longitude of the mirror candidate when ambiguous, degrees WGS84")] = None
    region_area_m2: Annotated[NonNeg | None, doc("area of the posterior's 95% highest-density region, m^2 (ml: a "
                                                 "posterior under correlated shadowing; the covariance and "
                                                 "radius95_m are that posterior's about the estimate)")] = None
    region_pieces: Annotated[Count | None, doc("connected parts of that region (more than one: several places fit)"
                                               )] = None
    region_top_mass: Annotated[Probability | None, doc("posterior probability of the region's largest part, 0-1"
                                                       )] = None
    shadowing_corr_m: Annotated[NonNeg | None, doc("the shadowing's correlation distance the region assumed, m "
                                                   "(fitted, at least 30 m): readings closer than this share "
                                                   "much of their error")] = None
    region_places: Annotated[Annotated[tuple[RegionPlace, ...], Meta(max_length=MAX_REGION_PLACES)] | None,
                             doc("the region's largest parts, largest first (ml: at most 4; where region_pieces > 1, "
                                 "the places the transmitter may be)")] = None


class ServiceStatus(_Message, frozen=True):
    """Periodic counters of a service (received, published, rejected by reason)."""

    t_ns: Annotated[TNs, doc("source time of the newest message handled (0 before any), UNIX epoch ns")]
    vehicle: Annotated[Id, doc("vehicle id")]
    service: Annotated[Id, doc("service name")]
    instance: Annotated[Id, doc("service instance id")]
    counters: Annotated[dict[str, Count], doc("counter name -> count")]
    version: Annotated[str | None, doc("the service's rssiloc version (null from services before it was sent)")] = None


class TransmitterTruth(_Message, frozen=True):
    """A simulated transmitter: where it is and the channel the simulator gave it."""

    channel: Annotated[Channel, doc("receiver channel index")]
    role: Annotated[Id, doc("target or beacon (the known-position reference for calibration)")]
    lat: Annotated[Lat, doc("latitude, degrees WGS84")]
    lon: Annotated[Lon, doc("longitude, degrees WGS84")]
    height_m: Annotated[float, doc("antenna height above home, m")]
    p0_dbm: Annotated[Dbm, doc("mean received power at d0_m, dBm")]
    d0_m: Annotated[float, Meta(ge=0.001), doc("reference distance, m")]
    n: Annotated[float, Meta(ge=0.5, le=10.0), doc("path-loss exponent")]
    sigma_db: Annotated[NonNeg, doc("shadowing standard deviation, dB")]


class SimTruth(_Message, frozen=True):
    """The ground truth of a simulated flight, published by the simulator so recordings carry it."""

    t_ns: Annotated[TNs, doc("source time of the flight's start, UNIX epoch ns")]
    vehicle: Annotated[Id, doc("vehicle id")]
    scenario: Annotated[Id, doc("scenario name")]
    seed: Annotated[Int64, doc("simulation seed")]
    transmitters: Annotated[tuple[TransmitterTruth, ...], doc("targets and the beacon")]
    loiter_lat: Annotated[Lat | None, doc("first loiter centre latitude")] = None
    loiter_lon: Annotated[Lon | None, doc("first loiter centre longitude")] = None
    loiter_radius_m: Annotated[NonNeg | None, doc("first loiter radius, m")] = None
    loiter_t_start_ns: Annotated[TNs | None, doc("first loiter start, UNIX epoch ns")] = None
    loiter_t_end_ns: Annotated[TNs | None, doc("first loiter end, UNIX epoch ns")] = None


class AutopilotState(_Message, frozen=True):
    """What the autopilot (component 1 of the vehicle's system) says of itself in HEARTBEAT, published by ingest on
    every heartbeat: the planner commands only while `guided` is true."""

    t_ns: Annotated[TNs, doc("source time of the heartbeat (ingest's source clock), UNIX epoch ns")]
    vehicle: Annotated[Id, doc("vehicle id")]
    autopilot: Annotated[Annotated[int, Meta(ge=0, le=255)], doc("MAV_AUTOPILOT (3 ArduPilot, 12 PX4)")]
    vehicle_type: Annotated[Annotated[int, Meta(ge=0, le=255)], doc("MAV_TYPE (1 fixed wing, 2 quadrotor, ...)")]
    base_mode: Annotated[Annotated[int, Meta(ge=0, le=255)], doc("MAV_MODE_FLAG bits")]
    custom_mode: Annotated[Annotated[int, Meta(ge=0, le=2**32 - 1)], doc("autopilot-specific flight mode number")]
    mode: Annotated[Id, doc("flight mode name (GUIDED, AUTO, LOITER, RTL, ...; UNKNOWN)")]
    guided: Annotated[bool, doc("the autopilot is in the mode that accepts guided waypoints")]
    armed: Annotated[bool, doc("MAV_MODE_FLAG_SAFETY_ARMED is set")]


class Waypoint(_Message, frozen=True):
    """One planned point."""

    lat: Annotated[Lat, doc("latitude, degrees WGS84")]
    lon: Annotated[Lon, doc("longitude, degrees WGS84")]
    rel_alt_m: Annotated[Alt, doc("altitude above home, m")]
    loiter_radius_m: Annotated[NonNeg, doc("loiter radius about the point, m (0: hover or pass through)")] = 0.0


class GuidancePlan(_Message, frozen=True):
    """The planner's current plan for one vehicle: the next waypoints and what it expects them to bring."""

    t_ns: Annotated[TNs, doc("source time of the newest data the plan used, UNIX epoch ns")]
    vehicle: Annotated[Id, doc("vehicle id")]
    state: Annotated[Id, doc("advisory, engaged, holding, found, stale, refused, done")]
    waypoints: Annotated[tuple[Waypoint, ...], Meta(max_length=64), doc("next waypoints, first is the next target")]
    channel: Annotated[Channel | None, doc("the channel being searched (null when none is left)")] = None
    radius95_m: Annotated[NonNeg | None, doc("the searched channel's 95% radius now, m")] = None
    predicted_radius95_m: Annotated[NonNeg | None, doc("95% radius expected after the path, m")] = None
    information_gain: Annotated[float | None, doc("expected log det gain of the Fisher information, nats")] = None
    found: Annotated[tuple[Channel, ...], Meta(max_length=256), doc("channels marked found so far")] = ()
    reason: Annotated[Text | None, doc("why the state is what it is (stale, refused, ...)")] = None
    refused: Annotated[Count, doc("waypoints refused by the fence or altitude band so far")] = 0
    commands_sent: Annotated[Count, doc("commands published so far")] = 0
    wind_e_mps: Annotated[Annotated[float, Meta(ge=-100, le=100)] | None,
                          doc("the wind a fixed-wing's tracks were checked in, east component, m/s (estimated from "
                              "its fixes; null: not a fixed-wing)")] = None
    wind_n_mps: Annotated[Annotated[float, Meta(ge=-100, le=100)] | None,
                          doc("the same wind's north component, m/s")] = None


class GuidanceCommand(_Message, frozen=True):
    """A go-to command for the autopilot, sent on the link by `rssiloc ingest --accept-commands`."""

    t_ns: Annotated[TNs, doc("source time of the decision, UNIX epoch ns")]
    vehicle: Annotated[Id, doc("vehicle id")]
    seq: Annotated[Count, doc("command sequence number, increasing per planner")]
    lat: Annotated[Lat, doc("target latitude, degrees WGS84")]
    lon: Annotated[Lon, doc("target longitude, degrees WGS84")]
    rel_alt_m: Annotated[Alt, doc("target altitude above home, m")]
    loiter_radius_m: Annotated[NonNeg, doc("loiter radius about the target, m (0: hover / autopilot default)")] = 0.0
    speed_mps: Annotated[NonNeg | None, doc("ground speed to fly at, m/s (null: the autopilot's own)")] = None
    channel: Annotated[Channel | None, doc("the channel the command searches for")] = None
    source: Annotated[Id | None, doc("the planner process that sent it (its instance and a per-process suffix): "
                                     "sequence numbers increase per source (null: one anonymous source)")] = None
    auth: Annotated[Hex256 | None, doc("HMAC-SHA256 of the command's canonical encoding (this message with auth "
                                       "null) under the key shared by planner and ingest (--command-key), 64 "
                                       "lowercase hex digits (null: unsigned)")] = None


class GuidanceAck(_Message, frozen=True):
    """The autopilot's answer to one GuidanceCommand (or ingest's timeout), published by ingest."""

    t_ns: Annotated[TNs, doc("source time of the answer (ingest's source clock), UNIX epoch ns")]
    vehicle: Annotated[Id, doc("vehicle id")]
    seq: Annotated[Count, doc("the command's sequence number")]
    result: Annotated[Id, doc("accepted, rejected, timeout, not-sent")]
    command: Annotated[Id, doc("what was sent: mission-item (MISSION_ITEM_INT current=2) or reposition")]
    code: Annotated[Int64 | None, doc("MAV_MISSION_RESULT or MAV_RESULT from the autopilot (null on timeout)")] = None
    detail: Annotated[Text | None, doc("a human-readable reason")] = None


MESSAGES: tuple[type[Struct], ...] = (RssiSample, VehiclePosition, Calibration, Estimate, ServiceStatus, SimTruth,
                                      AutopilotState, GuidancePlan, GuidanceCommand, GuidanceAck)
BY_NAME: dict[str, type[Struct]] = {cls.__name__: cls for cls in MESSAGES}

__all__ = [
    "BY_NAME",
    "MESSAGES",
    "T_NS_MAX",
    "AutopilotState",
    "Calibration",
    "Estimate",
    "GuidanceAck",
    "GuidanceCommand",
    "GuidancePlan",
    "RssiSample",
    "ServiceStatus",
    "SimTruth",
    "TransmitterTruth",
    "VehiclePosition",
    "Waypoint",
    "decode",
    "encode",
    "jsonschema_of",
]

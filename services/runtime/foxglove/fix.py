"""foxglove.LocationFix of a vehicle position and of an estimate (foxglove-sdk's message, protobuf-encoded).

A vehicle's fix carries its altitude (MSL, m), heading (radians clockwise from north, LocationFix's unit) and ENU
velocity; MAVLink's GLOBAL_POSITION_INT reports no accuracy, so its covariance type is UNKNOWN. An estimate's fix
carries the estimate's east/north covariance as the ENU matrix (row-major 3x3, m^2): KNOWN when the estimator
reported the covariance of one solution, APPROXIMATED when it is the second moment of the two mirror candidates
(ambiguous: not a Gaussian) or comes only from the 95% radius (an isotropic covariance whose 95% circle is that
radius), UNKNOWN when there is neither. The up variance is 0: an estimate is a 2-D position with no altitude (its
altitude is 0), and Foxglove's map reads east and north only.
"""

from __future__ import annotations

import math

from foxglove.messages import Color, KeyValuePair, LocationFix, Timestamp, Vector3
from foxglove.messages import LocationFixPositionCovarianceType as CovType

from rssiloc.schemas.messages import Estimate, VehiclePosition
from rssiloc.services.runtime.foxglove.geojson import CHI2_2_95

RGBA = tuple[float, float, float, float]
VEHICLE_RGBA: RGBA = (0.12, 0.47, 0.71, 1.0)
# one colour per method: ml (the default) stands out, the others are lighter
METHOD_RGBA: dict[str, RGBA] = {"ml": (0.84, 0.15, 0.16, 1.0), "svd": (0.17, 0.63, 0.17, 0.8),
                                "paper": (1.0, 0.5, 0.05, 0.8), "paper-rms": (0.58, 0.4, 0.74, 0.8)}
OTHER_RGBA: RGBA = (0.5, 0.5, 0.5, 0.8)


def timestamp(t_ns: int) -> Timestamp:
    return Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


def _color(rgba: RGBA) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def color_hex(method: str) -> str:
    """The method's colour as #rrggbb (for GeoJSON styles)."""
    return "#" + "".join(f"{round(v * 255):02x}" for v in METHOD_RGBA.get(method, OTHER_RGBA)[:3])


def vehicle_fix(pos: VehiclePosition) -> LocationFix:
    heading = None if pos.heading_deg is None else math.radians(pos.heading_deg)
    return LocationFix(timestamp=timestamp(pos.t_ns), frame_id=pos.vehicle, latitude=pos.lat, longitude=pos.lon,
                       altitude=pos.alt_m, position_covariance=[0.0] * 9,
                       position_covariance_type=CovType.Unknown, heading=heading,
                       velocity=Vector3(x=pos.ve_mps, y=pos.vn_mps, z=-pos.vd_mps), color=_color(VEHICLE_RGBA))


def estimate_covariance(est: Estimate) -> tuple[list[float], CovType]:
    """The ENU covariance (9,) m^2 row-major and its type, from the estimate's east/north covariance or radius."""
    ee, en, nn = est.cov_ee_m2, est.cov_en_m2, est.cov_nn_m2
    if ee is not None and en is not None and nn is not None:
        kind = CovType.Approximated if est.ambiguous else CovType.Known
        return [ee, en, 0.0, en, nn, 0.0, 0.0, 0.0, 0.0], kind
    if est.radius95_m is not None:
        sigma = est.radius95_m / math.sqrt(CHI2_2_95)  # the isotropic N(0, sigma^2 I) whose 95% circle is the radius
        var = sigma * sigma
        if math.isfinite(var):
            return [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, 0.0], CovType.Approximated
    return [0.0] * 9, CovType.Unknown


def estimate_fix(est: Estimate) -> LocationFix:
    cov, kind = estimate_covariance(est)
    meta = [KeyValuePair(key=k, value=v) for k, v in (
        ("vehicle", est.vehicle), ("channel", str(est.channel)), ("site", est.site), ("method", est.method),
        ("n_samples", str(est.n_samples)), ("iteration", str(est.iteration)),
        ("radius95_m", "" if est.radius95_m is None else f"{est.radius95_m:.1f}"),
        ("ambiguous", "true" if est.ambiguous else "false"))]
    return LocationFix(timestamp=timestamp(est.t_ns), frame_id=f"{est.vehicle}/{est.channel}", latitude=est.lat,
                       longitude=est.lon, altitude=0.0, position_covariance=cov, position_covariance_type=kind,
                       color=_color(METHOD_RGBA.get(est.method, OTHER_RGBA)), metadata=meta)

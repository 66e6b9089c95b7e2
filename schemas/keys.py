"""The key registry: every Zenoh key expression rssiloc uses, in one place.

Ids go in the path, versions never do. Every id is one key chunk (`ID_PATTERN`): no '/', no wildcards.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from rssiloc.schemas.messages import (
    ID_PATTERN,
    Calibration,
    Estimate,
    RssiSample,
    ServiceStatus,
    SimTruth,
    VehiclePosition,
)

ROOT = "rssiloc"
ALL = f"{ROOT}/**"  # the recorder's default: covers every key below (proved by a contract test)
ALIVE_PREFIX = f"{ROOT}/alive"

_ID = re.compile(ID_PATTERN)


RESERVED_VEHICLE_IDS = frozenset({"alive"})  # rssiloc/alive/** holds liveliness tokens


def _id(value: str, what: str) -> str:
    if not isinstance(value, str) or not _ID.fullmatch(value):
        raise ValueError(f"invalid {what} id {value!r}: use 1-64 of A-Z a-z 0-9 _ -")
    if what == "vehicle" and value in RESERVED_VEHICLE_IDS:
        raise ValueError(f"vehicle id {value!r} is reserved")
    return value


def _channel(value: int) -> str:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 255:
        raise ValueError(f"invalid channel {value!r}: an integer 0..255")
    return str(value)


def rssi(vehicle: str, channel: int) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/rssi/{_channel(channel)}"


def position(vehicle: str) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/position"


def calibration(vehicle: str, channel: int) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/calibration/{_channel(channel)}"


def estimate(vehicle: str, channel: int, site: str) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/estimate/{_channel(channel)}/{_id(site, 'site')}"


def status(vehicle: str, service: str) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/status/{_id(service, 'service')}"


def truth(vehicle: str) -> str:
    return f"{ROOT}/{_id(vehicle, 'vehicle')}/truth"


def alive(service: str, instance: str) -> str:
    return f"{ALIVE_PREFIX}/{_id(service, 'service')}/{_id(instance, 'instance')}"


def rssi_all(vehicle: str = "*") -> str:
    return f"{ROOT}/{vehicle}/rssi/*"


def calibration_all(vehicle: str = "*") -> str:
    return f"{ROOT}/{vehicle}/calibration/*"


def estimate_all(vehicle: str = "*", site: str = "*") -> str:
    return f"{ROOT}/{vehicle}/estimate/*/{site}"


@dataclass(frozen=True)
class KeySpec:
    """One row of the registry: a key template, the message on it, and who publishes it."""

    name: str
    template: str
    message: type | None
    publisher: str


REGISTRY: tuple[KeySpec, ...] = (
    KeySpec("rssi", f"{ROOT}/{{vehicle}}/rssi/{{channel}}", RssiSample, "ingest"),
    KeySpec("position", f"{ROOT}/{{vehicle}}/position", VehiclePosition, "ingest"),
    KeySpec("calibration", f"{ROOT}/{{vehicle}}/calibration/{{channel}}", Calibration, "estimator or operator"),
    KeySpec("estimate", f"{ROOT}/{{vehicle}}/estimate/{{channel}}/{{site}}", Estimate, "estimator"),
    KeySpec("status", f"{ROOT}/{{vehicle}}/status/{{service}}", ServiceStatus, "every service"),
    KeySpec("truth", f"{ROOT}/{{vehicle}}/truth", SimTruth, "simulator"),
    KeySpec("alive", f"{ALIVE_PREFIX}/{{service}}/{{instance}}", None, "every service (liveliness token)"),
)

_PARSERS: tuple[tuple[re.Pattern[str], KeySpec], ...] = tuple(
    (re.compile("^" + re.sub(r"\\\{(\w+)\\\}", r"(?P<\1>[^/]+)", re.escape(spec.template)) + "$"), spec)
    for spec in REGISTRY
)


def parse(key: str) -> tuple[KeySpec, dict[str, str]]:
    """Which registry entry a concrete key belongs to, and its ids; ValueError for a key outside the registry."""
    for pattern, spec in _PARSERS:
        m = pattern.match(key)
        if m:
            return spec, m.groupdict()
    raise ValueError(f"key {key!r} is not in the rssiloc registry")

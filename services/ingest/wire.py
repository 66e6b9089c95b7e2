"""The JSON payload of an ingest output, byte-identical to `schemas.validation.encode`, without its re-validation.

`encode` validates every message against its schema before serialising it (dataclass -> dict -> typed checks ->
JSON), which measured 18 us per RssiSample here: half of ingest's whole per-scan cost, and the difference between
~4,000 and the issue's 5,000 scans/s. Every value ingest publishes has already passed stricter checks than the
schema's (`validate`: RSSI -130..0 dBm within the schema's -200..50, lat/lon/altitude ranges, finite numbers; the
vehicle id is checked once when it is chosen), so the second validation can never fail on this path. A property
test asserts that `payload(msg) == encode(msg)` for what the decoder outputs.
"""

from __future__ import annotations

import dataclasses
import json

from schemas.messages import RssiSample, VehiclePosition

_FIELDS = {cls: tuple(f.name for f in dataclasses.fields(cls)) for cls in (RssiSample, VehiclePosition)}
_dumps = json.JSONEncoder(allow_nan=False, separators=(",", ":")).encode


def payload(msg: RssiSample | VehiclePosition) -> bytes:
    """JSON bytes of `msg`, fields in declaration order (exactly what `encode` produces for a valid message)."""
    return _dumps({name: getattr(msg, name) for name in _FIELDS[type(msg)]}).encode()

"""From a raw Zenoh sample (key, encoding, payload) to the message the map deriver (foxglove_map) takes, or None.

Only the messages the map draws are decoded (positions, estimates, the simulator's truth, plans); each is validated
like any bus message (the schemas codec, and its ids must agree with its key), so what the map shows is
exactly what a consumer of the bus would accept. Raises MessageError for a payload it would reject.
"""

from __future__ import annotations

from typing import Any

from rssiloc.schemas.messages import Estimate, GuidancePlan, SimTruth, VehiclePosition
from rssiloc.schemas.validation import MessageError, decode
from rssiloc.services.runtime.bus.zenoh_bus import key_mismatch, schema_name

MAPPED: dict[str, type] = {cls.__name__: cls for cls in (VehiclePosition, Estimate, SimTruth, GuidancePlan)}


def map_input(key: str, encoding: str, payload: bytes) -> Any | None:
    """The decoded message of a sample the map draws; None for every other sample; MessageError for a bad one."""
    cls = MAPPED.get(schema_name(encoding) or "")
    if cls is None:
        return None
    msg: Any = decode(cls, payload)
    mismatch = key_mismatch(key, msg)
    if mismatch:
        raise MessageError(f"{key}: {mismatch}")
    return msg

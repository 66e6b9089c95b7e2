"""`rssiloc.RegionStats`: the numbers of an estimate's 95% region, none of them null, for Foxglove's Plot panel.

Estimate's radius95_m may be null, and a nullable field has no datatype in Foxglove (its JSON Schema declares it
under allOf: schemas/validation.py), so the Plot panel cannot draw it from the Estimate topic; this message, sent
only when the region exists, can. JSON, with the JSON Schema below (which Foxglove's parser takes).
"""

from __future__ import annotations

import json
from typing import Any

from rssiloc.schemas.messages import Estimate
from rssiloc.services.runtime.foxglove.region import Region

REGION_STATS_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "rssiloc.RegionStats",
    "description": "The 95% region of one estimate (rssiloc view and the recorder derive it from the Estimate)",
    "type": "object",
    "properties": {
        "t_ns": {"type": "integer", "description": "the estimate's t_ns, UNIX epoch ns"},
        "radius95_m": {"type": "number", "description": "radius of the 95% circle about the estimate, m"},
        "semi_major95_m": {"type": "number", "description": "semi-major axis of a candidate's 95% ellipse, m"},
        "semi_minor95_m": {"type": "number", "description": "semi-minor axis of a candidate's 95% ellipse, m"},
        "shape": {"type": "string", "description": "ellipse, mirror (two candidates), places (a disc about each of "
                                                    "several places) or circle"},
        "n_samples": {"type": "integer", "description": "samples the estimate used"},
    },
    "required": ["t_ns", "radius95_m", "semi_major95_m", "semi_minor95_m", "shape", "n_samples"],
    "additionalProperties": False,
}
SCHEMA_BYTES = json.dumps(REGION_STATS_SCHEMA).encode()


def region_stats(est: Estimate, region: Region) -> bytes:
    """The RegionStats JSON of `est`'s `region`; radius95_m falls back to the semi-major axis without a radius."""
    radius = est.radius95_m if est.radius95_m is not None else region.semi_major_m
    return json.dumps({"t_ns": est.t_ns, "radius95_m": radius, "semi_major95_m": region.semi_major_m,
                       "semi_minor95_m": region.semi_minor_m, "shape": region.shape,
                       "n_samples": est.n_samples}, separators=(",", ":"), allow_nan=False).encode()

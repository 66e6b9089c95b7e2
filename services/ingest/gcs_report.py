"""The estimate on the pilot's own ground station, over MAVLink, with no plugin: what ingest sends back on the
autopilot link (a MAVLink router forwards it to every ground station, as it does the autopilot's own messages).

Per estimate (at most one per channel every MIN_INTERVAL_S of source time, the first at once):
- STATUSTEXT (NOTICE): "RSSI ch0 35.728067,-78.697304 r95 23m" - QGroundControl, Mission Planner and MAVProxy print
  it in their message consoles (and QGC speaks NOTICE and above);
- ADSB_VEHICLE at the estimate, callsign "RSSI<ch>", emitter type POINT_OBSTACLE, on the ground: both ground stations
  draw ADS-B traffic as a marker on their map from this message alone (QGC's ADSB vehicle layer, Mission Planner's
  ADSB overlay). Chosen over a mission item or a rally point: those would overwrite the pilot's own on the autopilot.
  The ICAO address is ICAO_BASE + channel (runtime/mavlink/gcs_wire.py, with the line's format and its reader).
Pure: messages as (name, fields) for the link to encode; no I/O, no clock but the estimates' own t_ns.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from rssiloc.schemas.messages import Estimate
from rssiloc.services.runtime.mavlink.gcs_wire import ICAO_BASE, status_text

__all__ = ["ICAO_BASE", "EstimateReport", "adsb_fields", "status_text"]

MIN_INTERVAL_S = 5.0  # per channel, source time: a 57.6 kbit/s radio is not flooded, a GCS map follows the fix
NS = 1_000_000_000
MAV_SEVERITY_NOTICE = 5
ADSB_ALTITUDE_GEOMETRIC = 1
ADSB_EMITTER_POINT_OBSTACLE = 19
ADSB_FLAGS = 1 | 2 | 16  # VALID_COORDS | VALID_ALTITUDE | VALID_CALLSIGN


def adsb_fields(est: Estimate) -> dict[str, Any]:
    """ADSB_VEHICLE's fields for a marker at the estimate (altitude 0: a ground transmitter)."""
    return {"ICAO_address": ICAO_BASE + est.channel, "lat": round(est.lat * 1e7), "lon": round(est.lon * 1e7),
            "altitude_type": ADSB_ALTITUDE_GEOMETRIC, "altitude": 0, "heading": 0, "hor_velocity": 0,
            "ver_velocity": 0, "callsign": f"RSSI{est.channel}"[:8].encode(),
            "emitter_type": ADSB_EMITTER_POINT_OBSTACLE, "tslc": 0, "flags": ADSB_FLAGS, "squawk": 0}


@dataclass
class EstimateReport:
    """Which estimates go to the ground station, and as what. `site`: only this estimator's (None: any)."""

    site: str | None = None
    min_interval_s: float = MIN_INTERVAL_S
    _last_ns: dict[tuple[str, int], int] = field(default_factory=dict)

    def on_estimate(self, est: Estimate) -> list[tuple[str, dict[str, Any]]]:
        """The messages to send for `est` (none when its channel was reported less than min_interval_s ago)."""
        if self.site is not None and est.site != self.site:
            return []
        key = (est.vehicle, est.channel)
        last = self._last_ns.get(key)
        if last is not None and 0 <= est.t_ns - last < self.min_interval_s * NS:
            return []
        self._last_ns[key] = est.t_ns
        return [("STATUSTEXT", {"severity": MAV_SEVERITY_NOTICE, "text": status_text(est).encode()}),
                ("ADSB_VEHICLE", adsb_fields(est))]

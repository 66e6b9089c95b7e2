"""The estimate as a stock ground station receives it: the STATUSTEXT console line and the ADS-B marker's address.

Written by ingest (services/ingest/gcs_report.py), read back by the MAVProxy module (services/mavproxy/): one home
for the format, so the reader parses exactly what the writer writes.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from rssiloc.schemas.messages import Estimate

STATUSTEXT_CHARS = 50  # MAVLink STATUSTEXT's text field
# the ADS-B marker's ICAO address is ICAO_BASE + channel: a block no real transponder uses (0x52xxxx is
# unallocated), so a GCS tracks one marker per channel and moves it as the estimate moves
ICAO_BASE = 0x525300
CHANNELS = 256  # the block's size: channels 0..255
_LINE = re.compile(r"RSSI ch(\d{1,3}) (-?\d{1,2}\.\d{6}),(-?\d{1,3}\.\d{6})(?: r95 (\d{1,7})m)?")


@dataclass(frozen=True)
class EstimateLine:
    """What the console line carries: channel, position (deg, 6 decimals: 0.1 m), the 95% radius (m, whole) or
    None."""

    channel: int
    lat: float
    lon: float
    radius95_m: float | None


def status_text(est: Estimate) -> str:
    """The console line: "RSSI ch2 35.728067,-78.697304 r95 18m" (the radius only when known)."""
    r95 = f" r95 {est.radius95_m:.0f}m" if est.radius95_m is not None else ""
    return f"RSSI ch{est.channel} {est.lat:.6f},{est.lon:.6f}{r95}"[:STATUSTEXT_CHARS]


def parse_status_text(text: str) -> EstimateLine | None:
    """The line status_text wrote, or None for any other text (the autopilot's own messages share the stream)."""
    m = _LINE.fullmatch(text.rstrip("\x00").strip())
    if m is None:
        return None
    channel, lat, lon = int(m[1]), float(m[2]), float(m[3])
    if channel >= CHANNELS or abs(lat) > 90.0 or abs(lon) > 180.0:
        return None
    return EstimateLine(channel, lat, lon, None if m[4] is None else float(m[4]))


def marker_channel(icao_address: int) -> int | None:
    """The channel of an ADS-B marker ingest sent (ICAO_BASE + channel), None for a real aircraft's address."""
    ch = icao_address - ICAO_BASE
    return ch if 0 <= ch < CHANNELS else None


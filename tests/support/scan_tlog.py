"""A tlog of RSSI_SCAN carrying their own position around a known transmitter, for the tests that run installed
tools (the wheel's console script, mavlogdump) on a real file."""

from __future__ import annotations

import math
import struct
from pathlib import Path

from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect

T0_US = 1_714_554_000_000_000
SCANS = 180
LAT0, LON0 = 47.3977, 8.5456  # the circle's centre, degrees
TX_NORTH_M, TX_EAST_M = 40.0, -25.0  # the transmitter from the centre, m


def write_scan_tlog(path: Path, n: int = SCANS) -> int:
    """A tlog of `n` RSSI_SCAN at 1 Hz carrying their own position: a 200 m circle at 100 m above a transmitter
    40 m north, 25 m west of the centre, RSSI = -40 - 25 log10(d) dBm on channel 0. Returns the scan count."""
    mod = mavlink_dialect.load()
    mav = mod.MAVLink(None, srcSystem=1, srcComponent=158)
    out = bytearray()
    m_per_deg = 111_320.0
    for i in range(n):
        t_us = T0_US + i * 1_000_000
        a = 2 * math.pi * i / 60
        north, east = 200 * math.cos(a), 200 * math.sin(a)
        lat = LAT0 + north / m_per_deg
        lon = LON0 + east / (m_per_deg * math.cos(math.radians(LAT0)))
        d = math.dist((north, east, 100.0), (TX_NORTH_M, TX_EAST_M, 0.0))
        rssi = [round((-40.0 - 25.0 * math.log10(d)) * 100)] + [32767] * 7
        frame = mod.MAVLink_rssi_scan_message(t_us, round(lat * 1e7), round(lon * 1e7), 600_000, 100_000, rssi)
        out += struct.pack(">Q", t_us) + bytes(frame.pack(mav))
    path.write_bytes(bytes(out))
    return n

"""A short flight as MAVLink 2 frames, the autopilot's own frames signed with a field key, for the signing tests of
ingest (in process and as a process): scans without a position, fixes, SYSTEM_TIME."""

from __future__ import annotations

import hashlib
from typing import Any

from rssiloc.schemas.messages import RssiSample
from rssiloc.services.runtime.geo.frame import haversine_m
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect

MOD = mavlink_dialect.load()
LAT0, LON0 = 473_977_000, 85_455_000  # degE7: the genuine track starts here
KEY = hashlib.sha256(b"field key").digest()
NO = 32767
NOPOS = 2147483647
T0_US = 1_700_000_000_000_000
BOOT0_MS = 100_000
FAR = 4_500_000  # 0.45 deg of latitude: 50 km


def mav(sysid: int, compid: int, key: bytes | None) -> Any:
    m = MOD.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        m.signing.secret_key = key
        m.signing.sign_outgoing = True
        m.signing.link_id = 1
        m.signing.timestamp = 600_000_000_000
    return m


def flight(n_scans: int = 30) -> tuple[list[bytes], int]:
    """Frames of a signed autopilot (SYSTEM_TIME 1 Hz, ATTITUDE and GLOBAL_POSITION_INT 4 Hz, flying north at 10
    m/s), a signed RF sensor (position-less RSSI_SCAN at 1 Hz), and an unsigned forger with the autopilot's ids
    (three GLOBAL_POSITION_INT 50 km away between every two genuine ones, and a wild SYSTEM_TIME each second).
    Returns the frames in order and the number of forged ones."""
    ap, sensor, forger = mav(1, 1, KEY), mav(1, 158, KEY), mav(1, 1, None)
    frames: list[bytes] = []
    forged = 0
    for i in range(4 * n_scans + 8):
        boot = BOOT0_MS + i * 250
        t_us = T0_US + (boot - BOOT0_MS) * 1000
        lat = LAT0 + i * 225  # 2.5 m per 0.25 s
        if i % 4 == 0:
            frames.append(bytes(ap.system_time_encode(t_us, boot).pack(ap)))
            frames.append(bytes(forger.system_time_encode(t_us + 86_400 * 10**6 * (i + 1), boot).pack(forger)))
            forged += 1
        frames.append(bytes(ap.attitude_encode(boot, 0.1, 0.0, 0.5, 0, 0, 0).pack(ap)))
        frames.append(bytes(ap.global_position_int_encode(boot, lat, LON0, 500_000, 100_000, 0, 1000, 0, 0)
                            .pack(ap)))
        for k in (60, 120, 180):  # a burst that agrees with itself: the position guard alone re-anchors on it
            frames.append(bytes(forger.global_position_int_encode(boot + k, lat + FAR, LON0, 500_000, 100_000,
                                                                  0, 0, 0, 0).pack(forger)))
            forged += 1
        if i % 4 == 2 and i // 4 < n_scans:
            frames.append(bytes(sensor.rssi_scan_encode(t_us - 50_000, NOPOS, NOPOS, 0, 0,
                                                        [-6000 - i, NO, NO, NO, NO, NO, NO, NO]).pack(sensor)))
    return frames, forged


def off_track_m(s: RssiSample) -> float:
    i = (s.t_ns // 1000 - T0_US) / 250_000  # the genuine track's index at the sample's time
    return float(haversine_m(s.lat, s.lon, (LAT0 + i * 225) / 1e7, LON0 / 1e7))

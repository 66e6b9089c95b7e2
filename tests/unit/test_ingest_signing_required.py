"""Ingest signing: with a key, unsigned or badly signed GLOBAL_POSITION_INT, ATTITUDE and SYSTEM_TIME
are rejected as RSSI_SCAN is, so a forged position or clock cannot move a signed scan (real MAVLink 2 signed
bytes through the reader and the decoder)."""

from __future__ import annotations

import hashlib
import logging
from typing import Any

import pytest

from rssiloc.schemas.messages import RssiSample
from rssiloc.services.ingest.decoder import Decoder
from rssiloc.services.ingest.reader import MessageReader
from rssiloc.services.ingest.signing import SignatureChecker
from rssiloc.services.runtime import mavlink_dialect
from rssiloc.services.runtime.counters import Counters
from rssiloc.services.runtime.geo import haversine_m

MOD = mavlink_dialect.load()
KEY = hashlib.sha256(b"field key").digest()
NO = 32767
NOPOS = 2147483647
T0_US = 1_700_000_000_000_000
BOOT0_MS = 100_000
LAT0, LON0 = 473_977_000, 85_455_000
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


def run(checker: SignatureChecker | None) -> tuple[list[RssiSample], Counters]:
    counters = Counters(logging.getLogger("test"))
    reader, decoder = MessageReader(counters, checker), Decoder(counters)
    frames, _ = flight()
    out: list[RssiSample] = []
    for f in frames:
        for m in reader.unit(f):
            out += [s for _, s in decoder.on_message(m) if isinstance(s, RssiSample)]
    out += [s for _, s in decoder.finish() if isinstance(s, RssiSample)]
    return out, counters


def off_track_m(s: RssiSample) -> float:
    i = (s.t_ns // 1000 - T0_US) / 250_000  # the genuine track's index at the sample's time
    return float(haversine_m(s.lat, s.lon, (LAT0 + i * 225) / 1e7, LON0 / 1e7))


@pytest.mark.timeout(20)
def test_forged_unsigned_position_and_clock_cannot_move_or_drop_signed_scans() -> None:
    samples, counters = run(SignatureChecker(KEY))
    _, forged = flight()
    assert len(samples) == 30  # every signed scan placed: no unsigned SYSTEM_TIME dropped one
    assert max(off_track_m(s) for s in samples) < 1.0  # and none moved toward the forged fixes 50 km away
    assert counters["rejected_unsigned"] == forged
    assert counters["attitudes"] > 0 and all(s.roll_deg is not None for s in samples)


@pytest.mark.timeout(20)
def test_without_signing_the_same_forgery_moves_scans() -> None:
    """The attack the rule stops (the table's row): without a key the forged fixes misplace signed scans."""
    samples, _ = run(None)
    assert sum(off_track_m(s) > 1000.0 for s in samples) + (30 - len(samples)) > 0


@pytest.mark.timeout(10)
@pytest.mark.parametrize("kind", ["gpi", "attitude", "system_time"])
def test_each_placing_kind_must_be_signed_with_the_key(kind: str) -> None:
    counters = Counters(logging.getLogger("test"))
    reader = MessageReader(counters, SignatureChecker(KEY))

    def frame(m: Any) -> bytes:
        if kind == "gpi":
            return bytes(m.global_position_int_encode(1, LAT0, LON0, 0, 0, 0, 0, 0, 0).pack(m))
        if kind == "attitude":
            return bytes(m.attitude_encode(1, 0.0, 0.0, 0.0, 0, 0, 0).pack(m))
        return bytes(m.system_time_encode(T0_US, 1).pack(m))

    assert reader.unit(frame(mav(1, 1, None))) == []
    assert reader.unit(frame(mav(1, 2, hashlib.sha256(b"wrong").digest()))) == []
    assert len(reader.unit(frame(mav(1, 3, KEY)))) == 1
    assert counters["rejected_unsigned"] == 1 and counters["rejected_bad_signature"] == 1

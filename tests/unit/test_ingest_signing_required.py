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
from rssiloc.services.runtime.bus.counters import Counters
from tests.support.signed_flight import KEY, LAT0, LON0, T0_US, flight, mav, off_track_m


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

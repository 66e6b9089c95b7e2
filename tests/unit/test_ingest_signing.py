"""MAVLink 2 signing: unsigned or wrongly signed RSSI_SCAN (and position) frames are rejected and counted."""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import pytest

from rssiloc.services.ingest.reader import MessageReader
from rssiloc.services.ingest.signing import SignatureChecker
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from rssiloc.services.runtime.mavlink.signing_key import load_key

MOD = mavlink_dialect.load()
KEY = hashlib.sha256(b"correct horse battery staple").digest()
NO = 32767


def signer(key: bytes | None, timestamp: int = 500_000_000_000) -> object:
    mav = MOD.MAVLink(None, srcSystem=1, srcComponent=158)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 3
        mav.signing.timestamp = timestamp
    return mav


def scan(mav: object, i: int = 0) -> bytes:
    return bytes(mav.rssi_scan_encode(1_700_000_000_000_000 + i, 473_977_000, 85_455_000, 0, 0,  # type: ignore
                                      [-5000, NO, NO, NO, NO, NO, NO, NO]).pack(mav))


def reader() -> tuple[MessageReader, Counters]:
    counters = Counters(logging.getLogger("test"))
    return MessageReader(counters, SignatureChecker(KEY)), counters


def test_load_key_raw_hex_and_passphrase(tmp_path: Path) -> None:
    (tmp_path / "raw").write_bytes(KEY)
    (tmp_path / "hex").write_text(KEY.hex() + "\n")
    (tmp_path / "pass").write_text("correct horse battery staple\n")
    assert load_key(tmp_path / "raw") == load_key(tmp_path / "hex") == load_key(tmp_path / "pass") == KEY
    (tmp_path / "empty").write_text("  \n")
    with pytest.raises(ValueError):
        load_key(tmp_path / "empty")


def test_signed_scan_accepted() -> None:
    r, counters = reader()
    mav = signer(KEY)
    got = r.unit(scan(mav, 1)) + r.unit(scan(mav, 2))
    assert [m.time_usec % 10 for m in got] == [1, 2]
    assert counters.rejected_total() == 0


def test_unsigned_scan_and_unsigned_position_rejected() -> None:
    r, counters = reader()
    mav = signer(None)
    assert r.unit(scan(mav)) == []
    assert counters["rejected_unsigned"] == 1
    gpi = bytes(mav.global_position_int_encode(1, 473977000, 85455000, 0, 0, 0, 0, 0, 0).pack(mav))  # type: ignore
    assert r.unit(gpi) == []  # issue 12: a position places readings, so it must be signed too
    assert counters["rejected_unsigned"] == 2


def test_wrong_key_rejected() -> None:
    r, counters = reader()
    assert r.unit(scan(signer(hashlib.sha256(b"wrong").digest()))) == []
    assert counters["rejected_bad_signature"] == 1


def test_tampered_signed_frame_rejected() -> None:
    r, counters = reader()
    frame = bytearray(scan(signer(KEY)))
    frame[12] ^= 0x01  # payload byte changed, CRC recomputed by an attacker who lacks the key
    crc = MOD.x25crc(bytes(frame[1:10 + frame[1]]) + bytes((MOD.MAVLink_rssi_scan_message.crc_extra,))).crc
    frame[10 + frame[1]:12 + frame[1]] = crc.to_bytes(2, "little")
    assert r.unit(bytes(frame)) == []
    assert counters["rejected_bad_signature"] == 1


def test_replay_rejected() -> None:
    r, counters = reader()
    frame = scan(signer(KEY))
    assert len(r.unit(frame)) == 1
    assert r.unit(frame) == []
    assert counters["rejected_replayed"] == 1


def test_forged_future_timestamp_does_not_block_genuine_frames() -> None:
    r, counters = reader()
    forged = scan(signer(hashlib.sha256(b"attacker").digest(), timestamp=2**47))
    assert r.unit(forged) == []
    assert len(r.unit(scan(signer(KEY), 7))) == 1
    assert counters["rejected_bad_signature"] == 1

"""Framing: a datagram is a unit, a stream resynchronises after a CRC failure, nothing valid is lost."""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from rssiloc.services.ingest.reader import MessageReader
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect

MOD = mavlink_dialect.load()
NO = 32767


def scan_frame(mav: Any, i: int) -> bytes:
    return bytes(MOD.MAVLink_rssi_scan_message(
        1_700_000_000_000_000 + i * 1000, 473_977_000 + i, 85_455_000, 500_000, 100_000,
        [-7000 - i, NO, NO, NO, NO, NO, NO, NO]).pack(mav))


def make() -> tuple[MessageReader, Counters, Any]:
    counters = Counters(logging.getLogger("test"))
    return MessageReader(counters), counters, MOD.MAVLink(None, srcSystem=1, srcComponent=1)


def times(msgs: list) -> list[int]:
    return [m.time_usec - 1_700_000_000_000_000 for m in msgs]


def test_garbage_in_one_datagram_never_costs_the_next() -> None:
    reader, counters, mav = make()
    # a start byte claiming 255 bytes: a parser that keeps its buffer waits for them and eats the next frames
    trap = bytes([0xFD, 0xFF, 0, 0, 0, 1, 1, 0xC8, 0xC7, 0])
    got = []
    for i in range(5):
        got += reader.unit(trap)
        got += reader.unit(scan_frame(mav, i))
    assert times(got) == [0, 1000, 2000, 3000, 4000]
    assert counters["rejected_truncated"] == 5


def test_stock_pymavlink_parser_does_lose_frames_after_such_garbage() -> None:
    """The measured failure that motivates the per-datagram framer."""
    _, _, mav = make()
    parser = MOD.MAVLink(None)
    parser.robust_parsing = True
    trap = bytes([0xFD, 0xFF, 0, 0, 0, 1, 1, 0xC8, 0xC7, 0])
    got = []
    for i in range(5):
        for data in (trap, scan_frame(mav, i)):
            got += [m for m in (parser.parse_buffer(data) or []) if m.get_type() == "RSSI_SCAN"]
    assert len(got) < 5


def test_garbage_around_frames_in_one_datagram() -> None:
    reader, counters, mav = make()
    rng = np.random.default_rng(1)
    data = rng.bytes(30) + scan_frame(mav, 1) + b"\xfe\x09junk" + scan_frame(mav, 2) + rng.bytes(7)
    assert times(reader.unit(data)) == [1000, 2000]
    assert counters.rejected_total() >= 2


def test_bad_crc_rejected_and_next_frame_in_datagram_kept() -> None:
    reader, counters, mav = make()
    bad = bytearray(scan_frame(mav, 1))
    bad[-2] ^= 0xFF
    assert times(reader.unit(bytes(bad) + scan_frame(mav, 2))) == [2000]
    assert counters["rejected_bad_crc"] == 1


def test_stream_resynchronises_after_a_corrupted_length_byte() -> None:
    reader, counters, mav = make()
    frames = [bytearray(scan_frame(mav, i)) for i in range(10)]
    frames[1][1] = 0xF0  # a length byte hit by noise: the frame now claims 240 bytes, swallowing the next ones
    stream = b"".join(bytes(f) for f in frames)
    got = []
    for k in range(0, len(stream), 7):  # arrives in small pieces, as from a serial port
        got += reader.feed(stream[k:k + 7])
    assert times(got) == [i * 1000 for i in range(10) if i != 1]
    assert counters["rejected_bad_crc"] >= 1


def test_quiet_stream_releases_frames_behind_a_false_long_frame() -> None:
    reader, _counters, mav = make()
    frames = [bytearray(scan_frame(mav, i)) for i in range(3)]
    frames[0][1] = 0xF0
    assert reader.feed(b"".join(bytes(f) for f in frames)) == []  # still waiting for the 240 claimed bytes
    assert times(reader.flush()) == [1000, 2000]


def test_stream_frame_split_across_reads() -> None:
    reader, _, mav = make()
    f = scan_frame(mav, 5)
    assert reader.feed(f[:11]) == []
    assert times(reader.feed(f[11:])) == [5000]


def test_unknown_message_id_passes_only_on_a_frame_boundary() -> None:
    reader, counters, mav = make()
    unknown = bytes([0xFD, 2, 0, 0, 0, 1, 1, 0x39, 0x30, 0x00, 0xAA, 0xBB, 0x12, 0x34])  # msgid 12345
    assert times(reader.unit(unknown + scan_frame(mav, 3))) == [3000]
    assert counters["frames_unknown"] == 1


def test_other_known_messages_counted_not_decoded() -> None:
    reader, counters, mav = make()
    hb = bytes(mav.vfr_hud_encode(20.0, 21.0, 90, 50, 100.0, 0.5).pack(mav))  # HEARTBEAT is decoded now (issue 15)
    assert reader.unit(hb) == []
    assert counters["frames_other"] == 1 and counters["frames"] == 1


def test_mavlink1_frames_are_read() -> None:
    reader, _, mav = make()
    gpi = bytes(mav.global_position_int_encode(1000, 473977000, 85455000, 500000, 100000, 0, 0, 0, 9000)
                .pack(mav, force_mavlink1=True))
    assert gpi[0] == 0xFE
    (m,) = reader.unit(gpi)
    assert m.get_type() == "GLOBAL_POSITION_INT" and m.lat == 473977000

"""Property tests of the frame -> sample path (hypothesis)."""

from __future__ import annotations

import logging
from types import SimpleNamespace

from hypothesis import given, settings
from hypothesis import strategies as st

from rssiloc.schemas.messages import RssiSample
from rssiloc.schemas.validation import decode, encode
from rssiloc.services.ingest.decoder import Decoder
from rssiloc.services.ingest.reader import MessageReader
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect

MOD = mavlink_dialect.load()
NO = 32767

reading = st.one_of(st.just(NO), st.integers(-13000, 0))
scan_fields = st.fixed_dictionaries({
    "time_usec": st.integers(1_420_070_400_000_000, 4_102_444_800_000_000),  # 2015..2100: others are bad_time
    "lat": st.integers(-899_000_000, 899_000_000).filter(lambda v: abs(v) >= 100_000),  # |lat| > 89.9: polar
    "lon": st.integers(-1_800_000_000, 1_800_000_000),
    "alt": st.integers(-1_000_000, 20_000_000),
    "relative_alt": st.integers(-1_000_000, 20_000_000),
    "rssi": st.lists(reading, min_size=8, max_size=8),
    "sysid": st.integers(1, 255),
    "mavlink_v2_seq": st.integers(0, 255),
})
PROPS = settings(max_examples=150, deadline=None)


def pipeline() -> tuple[MessageReader, Decoder, Counters]:
    counters = Counters(logging.getLogger("test"))
    return MessageReader(counters), Decoder(counters), counters


def pack(f: dict) -> bytes:
    mav = MOD.MAVLink(None, srcSystem=f["sysid"], srcComponent=158)
    mav.seq = f["mavlink_v2_seq"]
    msg = MOD.MAVLink_rssi_scan_message(f["time_usec"], f["lat"], f["lon"], f["alt"], f["relative_alt"], f["rssi"])
    return bytes(msg.pack(mav))


@PROPS
@given(scan_fields, st.binary(max_size=64), st.binary(max_size=64))
def test_a_scan_frame_gives_exactly_its_samples_whatever_surrounds_it(f: dict, before: bytes, after: bytes) -> None:
    reader, decoder, counters = pipeline()
    made = [o for m in reader.unit(before + pack(f) + after) for o in decoder.on_message(m)]
    outs = [(key, s) for key, s in made if isinstance(s, RssiSample)]
    assert len(outs) == len(made), "a scan frame made something other than samples"
    want = [(ch, v) for ch, v in enumerate(f["rssi"]) if v != NO]
    assert [(s.channel, s.rssi_dbm) for _, s in outs] == [(ch, v / 100) for ch, v in want]
    for key, s in outs:
        assert key == f"rssiloc/v{f['sysid']}/rssi/{s.channel}"
        assert s.t_ns == f["time_usec"] * 1000
        assert (s.lat, s.lon) == (f["lat"] / 1e7, f["lon"] / 1e7)
        assert (s.alt_m, s.rel_alt_m) == (f["alt"] / 1000, f["relative_alt"] / 1000)
    assert counters["samples"] == len(want)


@PROPS
@given(st.lists(st.binary(max_size=300), max_size=8))
def test_arbitrary_bytes_never_raise_and_never_make_samples(datagrams: list[bytes]) -> None:
    reader, decoder, counters = pipeline()
    for data in datagrams:
        for m in reader.unit(data):
            assert decoder.on_message(m) == []
        reader.feed(data)
    assert counters["samples"] == 0


@PROPS
@given(st.lists(scan_fields, min_size=1, max_size=6), st.integers(1, 97))
def test_a_stream_cut_anywhere_gives_every_frame_once(fields: list[dict], piece: int) -> None:
    reader, _, _ = pipeline()
    stream = b"".join(pack(f) for f in fields)
    got = []
    for k in range(0, len(stream), piece):
        got += reader.feed(stream[k:k + piece])
    assert [m.time_usec for m in got] == [f["time_usec"] for f in fields]


@PROPS
@given(scan_fields, st.integers(0, 2**31), st.integers(-30000, 30000), st.integers(0, 65535))
def test_decoder_outputs_pass_the_schema(f: dict, boot_ms: int, v: int, hdg: int) -> None:
    _, decoder, _ = pipeline()
    outs = decoder.on_rssi_scan(f["sysid"], SimpleNamespace(**f))
    decoder.on_system_time(1, SimpleNamespace(time_unix_usec=1_700_000_000_000_000, time_boot_ms=boot_ms))
    gpi = SimpleNamespace(time_boot_ms=boot_ms, lat=f["lat"], lon=f["lon"], alt=f["alt"],
                          relative_alt=f["relative_alt"], vx=v, vy=-v, vz=v // 7, hdg=hdg)
    outs += decoder.on_global_position(1, gpi)
    assert outs
    for _key, msg in outs:
        assert decode(type(msg), encode(msg)) == msg  # encode raises on anything the schema rejects

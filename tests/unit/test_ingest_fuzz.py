"""Ingest's frame path under fuzzing (hypothesis): framing + reader + decoder never raise on random bytes
or on random mutations of valid frame streams (bit flips, truncations, insertions, splices of partial frames), and
every valid frame that was not corrupted still comes out as its samples, on the datagram and the stream path."""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rssiloc.schemas.messages import RssiSample
from rssiloc.services.ingest.decoder import Decoder
from rssiloc.services.ingest.reader import MessageReader
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect

MOD = mavlink_dialect.load()
NO = 32767
T0_US = 1_700_000_000_000_000
EXAMPLES = int(os.environ.get("RSSILOC_FUZZ_EXAMPLES", "1500"))  # per test; the report's run used 20000
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
VOLUME = {"examples": 0, "bytes": 0, "frames": 0}  # what the tests ran (printed by -s, quoted in the report)


@pytest.fixture(scope="module", autouse=True)
def _report_volume() -> Iterator[None]:
    yield
    print(f"\nfuzz volume: {VOLUME}")  # shown with -s


def quiet() -> Counters:
    logger = logging.getLogger("fuzz")
    logger.disabled = True
    return Counters(logger)


def pipeline() -> tuple[MessageReader, Decoder]:
    counters = quiet()
    return MessageReader(counters), Decoder(counters)


def frame(i: int, seq: int) -> bytes:
    """Scan i of a vehicle flying north at 10 m/s, one scan a second, channel 0 = -50.00 - i/100 dBm (MAVLink 2:
    RSSI_SCAN's id needs it)."""
    mav = MOD.MAVLink(None, srcSystem=1, srcComponent=158)
    mav.seq = seq
    msg = MOD.MAVLink_rssi_scan_message(T0_US + i * 1_000_000, 473_977_000 + i * 900, 85_455_000, 500_000, 100_000,
                                        [-5000 - i, NO, -7000, NO, NO, NO, NO, NO])
    return bytes(msg.pack(mav))


def heartbeat(seq: int, v1: bool) -> bytes:
    """A valid frame of another kind (MAVLink 1 or 2), which must pass without taking a scan with it."""
    mav = MOD.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.seq = seq
    return bytes(mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav, force_mavlink1=v1))


@dataclass
class Built:
    stream: bytes
    intact: list[int]  # scan indexes whose frame is untouched in the stream


mutation = st.sampled_from(["intact", "intact", "intact", "flip", "truncate_tail", "truncate_head", "insert",
                            "splice", "drop"])
garbage = st.one_of(st.binary(max_size=40),
                    st.builds(lambda b, stx: bytes([stx]) + b, st.binary(max_size=60), st.sampled_from([0xFD, 0xFE])),
                    st.builds(heartbeat, st.integers(0, 255), st.booleans()))


@st.composite
def mutated_stream(draw: st.DrawFn) -> Built:
    n = draw(st.integers(1, 12))
    frames = [frame(i, draw(st.integers(0, 255))) for i in range(n)]
    out = bytearray()
    intact: list[int] = []
    for i, f in enumerate(frames):
        if draw(st.booleans()):
            out += draw(garbage)  # an insertion between frames
        kind = draw(mutation)
        if kind == "intact":
            out += f
            intact.append(i)
        elif kind == "flip":
            b = bytearray(f)
            for _ in range(draw(st.integers(1, 3))):
                k = draw(st.integers(0, len(b) - 1))
                b[k] ^= 1 << draw(st.integers(0, 7))
            if bytes(b) == f:  # flips that cancel out leave the frame valid
                intact.append(i)
            out += b
        elif kind == "truncate_tail":
            out += f[:draw(st.integers(0, len(f) - 1))]
        elif kind == "truncate_head":
            out += f[draw(st.integers(1, len(f))):]
        elif kind == "insert":
            k = draw(st.integers(1, len(f) - 1))
            out += f[:k] + draw(st.binary(min_size=1, max_size=20)) + f[k:]
        elif kind == "splice":  # the head of this frame joined to the tail of another: a link that lost bytes
            g = frames[draw(st.integers(0, n - 1))]
            joined = f[:draw(st.integers(1, len(f) - 1))] + g[draw(st.integers(1, len(g) - 1)):]
            if joined not in frames:  # a head that equals g's own head rebuilds g whole: a copy, not damage
                out += joined
        # "drop": the frame is lost altogether
    if draw(st.booleans()):
        out += draw(garbage)
    return Built(bytes(out), intact)


def channel0(samples: list[RssiSample]) -> list[int]:
    """Scan indexes of the channel-0 samples (their RSSI encodes the index)."""
    return [round(-s.rssi_dbm * 100) - 5000 for s in samples if s.channel == 0]


def run_stream(stream: bytes, cuts: list[int], as_unit: bool) -> list[RssiSample]:
    reader, decoder = pipeline()
    msgs = []
    if as_unit:
        msgs = reader.unit(stream)
    else:
        k = 0
        for c in cuts:
            msgs += reader.feed(stream[k:k + c])
            k += c
        msgs += reader.feed(stream[k:]) + reader.flush()
    out = [s for m in msgs for _, s in decoder.on_message(m) if isinstance(s, RssiSample)]
    return out + [s for _, s in decoder.finish() if isinstance(s, RssiSample)]


@FUZZ
@given(mutated_stream(), st.lists(st.integers(1, 64), max_size=40), st.booleans())
def test_every_intact_frame_comes_out_of_a_mutated_stream(built: Built, cuts: list[int], as_unit: bool) -> None:
    VOLUME["examples"] += 1
    VOLUME["bytes"] += len(built.stream)
    VOLUME["frames"] += len(built.intact)
    got = channel0(run_stream(built.stream, cuts, as_unit))
    assert set(built.intact) <= set(got), (built.intact, got)
    assert got == sorted(set(got))  # in order, each once


@FUZZ
@given(st.lists(st.binary(max_size=600), max_size=10), st.lists(st.integers(1, 97), max_size=10))
def test_random_bytes_never_raise_and_never_make_samples(datagrams: list[bytes], cuts: list[int]) -> None:
    VOLUME["examples"] += 1
    VOLUME["bytes"] += sum(map(len, datagrams))
    reader, decoder = pipeline()
    for d in datagrams:
        for m in reader.unit(d) + reader.feed(d[:cuts[0]] if cuts else d):
            assert decoder.on_message(m) == []
    for m in reader.flush():
        assert decoder.on_message(m) == []
    assert decoder.counters["samples"] == 0

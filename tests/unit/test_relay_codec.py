"""The radio encoding (services/relay/codec.py): lossless for what ingest decodes from MAVLink,
within the stated resolution otherwise, smaller per sample than RSSI_SCAN + ATTITUDE, and its decoder raises only
RadioError on any input (hypothesis)."""

from __future__ import annotations

import contextlib
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rssiloc.schemas.messages import RssiSample
from rssiloc.services.relay.codec import Extra, RadioError, decode_batch, encode_batch
from tests.stock_mavlink import build_stock_dialect

T0 = 1_714_554_000_000_000_000


def scans(n_scans: int, n_channels: int, attitude: bool = True, seed: int = 1) -> list[RssiSample]:
    """What ingest publishes from RSSI_SCAN + ATTITUDE: integers divided as ingest divides them."""
    rng = random.Random(seed)
    out = []
    for k in range(n_scans):
        lat, lon, alt, rel = 407_000_000 + 90 * k, -740_000_000 - 50 * k, 120_000 + 7 * k, 40_000 + 7 * k
        att = (rng.uniform(-30, 30), rng.uniform(-10, 10), rng.uniform(0, 360)) if attitude else (None,) * 3
        for ch in range(n_channels):
            out.append(RssiSample(T0 + k * 1_000_000_000, "v1", ch, lat / 1e7, lon / 1e7, alt / 1000.0, rel / 1000.0,
                                  rng.randint(-9000, -4000) / 100.0, *att))
    return out


def by_identity(samples: list[RssiSample]) -> list[RssiSample]:
    return sorted(samples, key=lambda s: (s.t_ns, s.channel))


@pytest.mark.parametrize(("n_scans", "n_channels"), [(1, 1), (1, 8), (3, 2), (10, 8), (0, 0)])
def test_round_trip_is_exact_for_mavlink_values_and_attitude_within_a_hundredth(n_scans: int, n_channels: int) -> None:
    samples = scans(n_scans, n_channels)
    got = decode_batch("v1", encode_batch(7, samples))
    assert got.seq == 7 and len(got.samples) == len(samples)
    for a, b in zip(by_identity(samples), got.samples, strict=True):
        assert (a.t_ns, a.channel, a.lat, a.lon, a.alt_m, a.rel_alt_m, a.rssi_dbm) == \
               (b.t_ns, b.channel, b.lat, b.lon, b.alt_m, b.rel_alt_m, b.rssi_dbm)  # bit-identical
        for x, y in ((a.roll_deg, b.roll_deg), (a.pitch_deg, b.pitch_deg), (a.yaw_deg, b.yaw_deg)):
            assert x is not None and y is not None and abs(x - y) <= 0.005


def test_missing_attitude_channels_above_7_repeated_readings_and_extras_survive() -> None:
    base = scans(1, 1, attitude=False)[0]
    samples = [base, RssiSample(base.t_ns, "v1", 200, base.lat, base.lon, base.alt_m, base.rel_alt_m, -50.0),
               RssiSample(base.t_ns, "v1", 0, base.lat, base.lon, base.alt_m, base.rel_alt_m, -61.25)]  # repeated
    extra = Extra("rssiloc/v1/calibration/0", "Calibration", b'{"x":1}')
    got = decode_batch("v1", encode_batch(0, samples, [extra]))
    assert sorted((s.channel, s.rssi_dbm, s.roll_deg) for s in got.samples) == \
           [(0, base.rssi_dbm, None), (0, -61.25, None), (200, -50.0, None)]
    assert got.extras == [extra]


def mavlink_frame_bytes() -> tuple[int, int]:
    """Bytes of one RSSI_SCAN frame (8 channels, with position) and one ATTITUDE frame as MAVLink 2 sends them."""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        m = build_stock_dialect(Path(tmp))
        mav = m.MAVLink(None, srcSystem=1, srcComponent=191)
        scan = m.MAVLink_rssi_scan_message(T0 // 1000, 407_000_000, -740_000_000, 120_000, 40_000, [-7150] * 8)
        attitude = m.MAVLink_attitude_message(1000, 0.1, -0.05, 1.2, 0.01, 0.01, 0.01)
        return len(scan.pack(mav)), len(attitude.pack(mav))


def test_bytes_per_sample_are_within_the_goal_of_one_and_a_half_rssi_scan_frames() -> None:
    """Issue 17's goal: bytes per sample on the radio <= 1.5x the RSSI_SCAN frame's (8 channels with position);
    the batch also carries the attitude, which MAVLink sends in another ATTITUDE frame."""
    scan, attitude = mavlink_frame_bytes()
    one_scan = len(encode_batch(12345, scans(1, 8)))  # a live batch: one scan, sent at once
    assert one_scan / 8 <= 1.5 * scan / 8, (one_scan, scan)
    assert one_scan <= scan + attitude  # the same content as MAVLink's two frames, in fewer bytes
    assert len(encode_batch(12345, scans(10, 8))) / 80 <= scan / 8  # a history chunk: smaller still


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=300))
def test_any_bytes_decode_or_raise_radio_error(data: bytes) -> None:
    try:
        got = decode_batch("v1", data)
    except RadioError:
        return
    assert all(isinstance(s, RssiSample) for s in got.samples)


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_mutated_batches_decode_or_raise_radio_error(data: st.DataObject) -> None:
    payload = bytearray(encode_batch(3, scans(2, 3), [Extra("rssiloc/v1/truth", "SimTruth", b"{}")]))
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(payload) - 1))
        payload[i] = data.draw(st.integers(0, 255))
    with contextlib.suppress(RadioError):
        decode_batch("v1", bytes(payload))

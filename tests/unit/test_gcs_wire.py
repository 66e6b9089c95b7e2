"""The estimate's console line (services/runtime/mavlink/gcs_wire.py): what ingest writes, the MAVProxy module reads
back, for any estimate; any other text (an autopilot's own messages share the stream) is not an estimate, and never an
error."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from rssiloc.schemas.messages import Estimate
from rssiloc.services.runtime.mavlink.gcs_wire import (
    CHANNELS,
    ICAO_BASE,
    STATUSTEXT_CHARS,
    marker_channel,
    parse_status_text,
    status_text,
)


def estimate(channel: int, lat: float, lon: float, r95: float | None) -> Estimate:
    return Estimate(t_ns=1, vehicle="v1", channel=channel, site="gcs", method="ml", lat=lat, lon=lon, n_samples=50,
                    radius95_m=r95)


@given(st.integers(0, CHANNELS - 1), st.floats(-90, 90), st.floats(-180, 180),
       st.none() | st.floats(0, 999_999, allow_nan=False))
@settings(max_examples=500, deadline=None)
def test_the_line_reads_back_what_was_written(channel: int, lat: float, lon: float, r95: float | None) -> None:
    text = status_text(estimate(channel, lat, lon, r95))
    assert len(text) <= STATUSTEXT_CHARS
    got = parse_status_text(text)
    assert got is not None and got.channel == channel
    assert abs(got.lat - lat) <= 5e-7 and abs(got.lon - lon) <= 5e-7  # 6 decimals, rounded
    assert (got.radius95_m is None) == (r95 is None)
    if r95 is not None and got.radius95_m is not None:
        assert abs(got.radius95_m - r95) <= 0.5


@given(st.text(max_size=80))
@settings(max_examples=2000, deadline=None)
def test_any_other_text_is_not_an_estimate_and_never_raises(text: str) -> None:
    got = parse_status_text(text)
    assert got is None or text.strip("\x00 \t\n\r\x0b\x0c").startswith("RSSI ch")


def test_autopilot_messages_and_out_of_range_lines_are_not_estimates() -> None:
    for text in ("PreArm: EKF3 waiting for GPS config data", "RSSI ch2", "RSSI ch256 1.000000,2.000000",
                 "RSSI ch1 91.000000,2.000000", "RSSI ch1 1.0,2.0", "RSSI ch1 1.000000,2.000000 r95 -3m",
                 "rssi ch1 1.000000,2.000000"):
        assert parse_status_text(text) is None, text
    assert parse_status_text("RSSI ch1 1.000000,2.000000\x00\x00") is not None  # STATUSTEXT's NUL padding


def test_the_marker_address_block() -> None:
    assert marker_channel(ICAO_BASE + 7) == 7
    assert marker_channel(ICAO_BASE - 1) is None and marker_channel(ICAO_BASE + CHANNELS) is None
    assert marker_channel(0xA1B2C3) is None  # a real aircraft

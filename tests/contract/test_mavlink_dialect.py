"""The MAVLink dialect: RSSI_SCAN exactly as specified, and the generated module agrees with an independent build."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from rssiloc.services.runtime import mavlink_dialect

from tests.stock_mavlink import build_stock_dialect

RSSI_SCAN_FIELDS = [
    ("uint64_t", "time_usec"),
    ("int32_t", "lat"),
    ("int32_t", "lon"),
    ("int32_t", "alt"),
    ("int32_t", "relative_alt"),
    ("int16_t[8]", "rssi"),
]


def test_xml_defines_rssi_scan_exactly() -> None:
    root = ET.parse(mavlink_dialect.XML).getroot()
    assert [i.text for i in root.findall("include")] == ["common.xml"]
    (msg,) = [m for m in root.iter("message") if m.get("name") == "RSSI_SCAN"]
    assert msg.get("id") == "51000"
    assert [(f.get("type"), f.get("name")) for f in msg.findall("field")] == RSSI_SCAN_FIELDS
    assert msg.find("extensions") is None


def test_generated_module_matches_an_independent_mavgen_build(tmp_path: Path) -> None:
    other = build_stock_dialect(tmp_path, "independent")
    ours = mavlink_dialect.load()
    assert ours.MAVLINK_MSG_ID_RSSI_SCAN == other.MAVLINK_MSG_ID_RSSI_SCAN == 51000
    assert ours.MAVLink_rssi_scan_message.crc_extra == other.MAVLink_rssi_scan_message.crc_extra

    # A frame packed by one decodes identically in the other: same wire format.
    rssi = [-7150, -12000, 32767, 32767, 32767, 32767, 32767, -1000]
    frame = ours.MAVLink_rssi_scan_message(1_700_000_000_123_456, 408_060_000, 293_590_000, 150_000, 100_000,
                                           rssi).pack(ours.MAVLink(None, 1, 191))
    (decoded,) = other.MAVLink(None).parse_buffer(frame)
    assert decoded.get_type() == "RSSI_SCAN"
    assert (decoded.time_usec, decoded.lat, decoded.lon, decoded.alt, decoded.relative_alt) == (
        1_700_000_000_123_456, 408_060_000, 293_590_000, 150_000, 100_000)
    assert list(decoded.rssi) == rssi
    assert frame[0] == 0xFD  # MAVLink 2: ids above 255 need it


def test_stale_generated_module_is_regenerated(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """load() regenerates when the recorded digest differs from the XML on disk (a dialect can never be stale)."""
    gen = tmp_path / "gen"
    gen.mkdir()
    (gen / "rssiloc_mavlink.py").write_text("raise RuntimeError('stale module must not be imported')\n")
    (gen / "rssiloc_mavlink.sha256").write_text("0" * 64)
    monkeypatch.setattr(mavlink_dialect, "MODULE_PATH", gen / "rssiloc_mavlink.py")
    monkeypatch.setattr(mavlink_dialect, "HASH_PATH", gen / "rssiloc_mavlink.sha256")
    monkeypatch.setattr(mavlink_dialect, "_module", None)
    monkeypatch.setitem(__import__("sys").modules, "rssiloc_mavlink", None)
    module = mavlink_dialect.load()
    assert module.MAVLINK_MSG_ID_RSSI_SCAN == 51000
    assert (gen / "rssiloc_mavlink.sha256").read_text() == mavlink_dialect._xml_digest()

"""The MAVLink dialect: RSSI_SCAN exactly as specified, and the generated module agrees with an independent build."""

from __future__ import annotations

import shutil
import sys
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import pymavlink
import pytest

from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from tests.stock_mavlink import REPO, build_stock_dialect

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


def test_stale_generated_module_is_regenerated_in_a_checkout(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """In a source checkout, load() regenerates when the recorded digest differs from the XML on disk."""
    gen = tmp_path / "gen"
    gen.mkdir()
    (gen / "rssiloc_mavlink.py").write_text("raise RuntimeError('stale module must not be imported')\n")
    (gen / "rssiloc_mavlink.sha256").write_text("0" * 64)
    monkeypatch.setattr(mavlink_dialect, "CHECKOUT", True)
    monkeypatch.setattr(mavlink_dialect, "MODULE_PATH", gen / "rssiloc_mavlink.py")
    monkeypatch.setattr(mavlink_dialect, "HASH_PATH", gen / "rssiloc_mavlink.sha256")
    monkeypatch.setattr(mavlink_dialect, "_module", None)
    monkeypatch.setitem(sys.modules, "rssiloc_mavlink", None)
    module = mavlink_dialect.load()
    assert module.MAVLINK_MSG_ID_RSSI_SCAN == 51000
    assert (gen / "rssiloc_mavlink.sha256").read_text() == mavlink_dialect.xml_digest()


def test_stale_module_in_a_read_only_checkout_says_run_make_setup(tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    gen = tmp_path / "gen"
    gen.mkdir()
    (gen / "rssiloc_mavlink.py").write_text("raise RuntimeError('stale module must not be imported')\n")
    (gen / "rssiloc_mavlink.sha256").write_text("0" * 64)
    before = tree(gen)
    monkeypatch.setattr(mavlink_dialect, "CHECKOUT", True)
    monkeypatch.setattr(mavlink_dialect, "MODULE_PATH", gen / "rssiloc_mavlink.py")
    monkeypatch.setattr(mavlink_dialect, "HASH_PATH", gen / "rssiloc_mavlink.sha256")
    monkeypatch.setattr(mavlink_dialect, "_module", None)
    monkeypatch.setattr(mavlink_dialect.os, "access", lambda *_a, **_k: False)  # root passes any real mode bits
    with pytest.raises(mavlink_dialect.DialectError, match="run `make setup`"):
        mavlink_dialect.load()
    assert tree(gen) == before


def test_an_installed_package_imports_its_module_and_never_writes(tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """Outside a checkout (site-packages/rssiloc), load() never checks the digest nor writes: a stale-looking digest
    (pymavlink upgraded under it, say) still imports the packaged module, and a missing one is a clear error."""
    gen = tmp_path / "gen"
    gen.mkdir()
    source = mavlink_dialect.load().__file__
    assert source is not None
    shutil.copy(source, gen / "rssiloc_mavlink.py")
    (gen / "rssiloc_mavlink.sha256").write_text("0" * 64)
    before = tree(gen)
    monkeypatch.setattr(mavlink_dialect, "CHECKOUT", False)
    monkeypatch.setattr(mavlink_dialect, "MODULE_PATH", gen / "rssiloc_mavlink.py")
    monkeypatch.setattr(mavlink_dialect, "HASH_PATH", gen / "rssiloc_mavlink.sha256")
    monkeypatch.setattr(mavlink_dialect, "_module", None)
    monkeypatch.setitem(sys.modules, "rssiloc_mavlink", None)
    monkeypatch.setattr(mavlink_dialect, "build", lambda *a, **k: pytest.fail("an installed package built"))
    assert mavlink_dialect.load().__file__ == str(gen / "rssiloc_mavlink.py")
    assert tree(gen) == before

    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setattr(mavlink_dialect, "MODULE_PATH", empty / "rssiloc_mavlink.py")
    monkeypatch.setattr(mavlink_dialect, "_module", None)
    with pytest.raises(mavlink_dialect.DialectError, match="reinstall"):
        mavlink_dialect.load()
    assert list(empty.iterdir()) == []


def test_the_checkout_is_recognised_as_one() -> None:
    assert mavlink_dialect.CHECKOUT  # these tests run from the checkout (an editable install maps it)
    assert mavlink_dialect.XML == REPO / "schemas" / "mavlink" / "rssiloc.xml"


# The wire format as it was before the units became MAVLink's (issue 13): CRC_EXTRA and one packed frame.
CRC_EXTRA = 28
SAMPLE = (1_700_000_000_123_456, 408_060_000, 293_590_000, 150_000, 100_000,
          [-7150, -12000, 32767, 32767, 32767, 32767, 32767, -1000])
SAMPLE_FRAME = bytes.fromhex("fd2800000001bf38c70040222018240a060060805218f0d37f11f0490200a086010012e420d1ff7fff"
                             "7fff7fff7fff7f18fc8b98")


def test_wire_format_is_unchanged_by_the_units() -> None:
    mod = mavlink_dialect.load()
    assert mod.MAVLink_rssi_scan_message.crc_extra == CRC_EXTRA
    assert bytes(mod.MAVLink_rssi_scan_message(*SAMPLE).pack(mod.MAVLink(None, 1, 191))) == SAMPLE_FRAME
    (decoded,) = mod.MAVLink(None).parse_buffer(SAMPLE_FRAME)
    assert list(decoded.rssi) == SAMPLE[5]


def known_units() -> set[str]:
    xsd = ET.parse(Path(pymavlink.__file__).parent / "generator" / "mavschema.xsd").getroot()
    ns = {"xs": "http://www.w3.org/2001/XMLSchema"}
    (unit_type,) = [t for t in xsd.iterfind("xs:simpleType", ns) if t.get("name") == "SI_Unit"]
    return {e.get("value", "") for e in unit_type.iterfind("xs:restriction/xs:enumeration", ns)}


def test_every_unit_is_one_mavlink_knows_and_rssi_is_centi_dbm() -> None:
    root = ET.parse(mavlink_dialect.XML).getroot()
    fields = {f.get("name"): f for f in root.iter("field")}
    assert {f.get("units") for f in fields.values()} <= known_units()
    assert (fields["rssi"].get("units"), fields["rssi"].get("multiplier")) == ("dBm", "1E-2")  # value / 100 = dBm
    assert "centi-dBm" in (fields["rssi"].text or "")


def test_mavgen_strict_units_accepts_the_xml_and_rejects_cdbm(tmp_path: Path) -> None:
    out = mavlink_dialect.generate(tmp_path / "strict.py", strict_units=True)
    assert "MAVLINK_MSG_ID_RSSI_SCAN = 51000" in out.read_text()
    bad = tmp_path / "cdbm.xml"
    bad.write_text(mavlink_dialect.XML.read_text().replace('units="dBm" multiplier="1E-2"', 'units="cdBm"'))
    with pytest.raises(mavlink_dialect.DialectError, match=r"mavgen failed .*'cdBm' is not an element"):
        mavlink_dialect.generate(tmp_path / "bad.py", xml=bad, strict_units=True)
    assert not (tmp_path / "bad.py").exists()


def test_build_requirements_pin_pymavlink_as_the_constraints_do() -> None:
    """The generated module embeds pymavlink's common.xml: the build uses the pymavlink the project runs with."""
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    pins = [line for line in (REPO / "constraints.txt").read_text().splitlines() if line.startswith("pymavlink==")]
    requires = pyproject["build-system"]["requires"]
    assert pins and pins[0] in requires and pins[0] in pyproject["project"]["dependencies"]
    assert any(r.startswith("lxml") for r in requires)  # mavgen validates (and checks units) only with lxml


def tree(d: Path) -> dict[str, tuple[int, int]]:
    return {p.name: (p.stat().st_size, p.stat().st_mtime_ns) for p in d.iterdir()}

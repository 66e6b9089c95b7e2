"""`rssiloc mavlink dialect [--install-pymavlink]` in-process: what it writes, where, and its one-line failure."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from rssiloc.services import cli
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from rssiloc.services.runtime.mavlink import tools as mavlink_tools


def test_mavlink_is_a_command() -> None:
    assert cli.COMMANDS["mavlink"][0] == "rssiloc.services.runtime.mavlink.tools"


def test_without_a_flag_it_only_says_where_things_are(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["mavlink", "dialect"]) == 0
    out = capsys.readouterr().out
    assert str(mavlink_dialect.XML) in out and str(mavlink_dialect.MODULE_PATH) in out


def test_install_writes_the_xml_and_its_module_into_the_dialect_directory(tmp_path: Path,
                                                                          monkeypatch: pytest.MonkeyPatch,
                                                                          capsys: pytest.CaptureFixture[str]) -> None:
    v20 = tmp_path / "v20"
    v20.mkdir()
    for name in mavlink_dialect.INCLUDES:
        shutil.copy(mavlink_dialect.stock_dir() / name, v20 / name)
    monkeypatch.setattr(mavlink_dialect, "stock_dir", lambda: v20)
    assert cli.main(["mavlink", "dialect", "--install-pymavlink"]) == 0
    assert sorted(p.name for p in v20.iterdir()) == sorted([*mavlink_dialect.INCLUDES, "rssiloc.py", "rssiloc.xml"])
    assert (v20 / "rssiloc.xml").read_bytes() == mavlink_dialect.XML.read_bytes()
    text = (v20 / "rssiloc.py").read_text()
    assert "MAVLINK_MSG_ID_RSSI_SCAN = 51000" in text and 'WIRE_PROTOCOL_VERSION = "2.0"' in text
    assert "mavlogdump.py --dialect rssiloc" in capsys.readouterr().out


def test_a_pymavlink_it_may_not_write_is_one_line_and_exit_1(monkeypatch: pytest.MonkeyPatch,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    def denied(target: Path | None = None) -> tuple[Path, Path]:
        raise PermissionError(13, "Permission denied", "/usr/lib/python3/dist-packages/pymavlink/dialects/v20")

    monkeypatch.setattr(mavlink_tools, "install_pymavlink", denied)
    assert cli.main(["mavlink", "dialect", "--install-pymavlink"]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "permission denied" in err and "dist-packages/pymavlink" in err


@pytest.mark.parametrize("argv", [[], ["dialect", "--install"], ["dialect", "--install-pymavlink", "x"], ["dialects"]])
def test_bad_arguments_are_one_line_and_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["mavlink", *argv])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and len(err.strip().splitlines()) == 1 and "error: " in err, err

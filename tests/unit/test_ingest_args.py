"""Ingest: flags are checked before any session opens or file is touched (exit 2, one line), and the
MAVLink listener defaults to loopback."""

from __future__ import annotations

from pathlib import Path

import pytest

from rssiloc.services.ingest.__main__ import build_parser, main


@pytest.mark.timeout(10)
@pytest.mark.parametrize(("flags", "words"), [
    (["--mavlink", "foo:127.0.0.1:14550"], "unknown scheme"),
    (["--mavlink", "udpin:127.0.0.1:0"], "port 0"),
    (["--mavlink", "udpin:127.0.0.1:70000"], "port 70000"),
    (["--mavlink", "udpin::14550"], "HOST:PORT"),
    (["--mavlink", "tcp:localhost:http"], "HOST:PORT"),
    (["--mavlink", "udpout:127.0.0.1"], "HOST:PORT"),
    (["--mavlink", "/nonexistent/flight.tlog"], "no such tlog file"),
    (["--mavlink", ""], "empty"),
    (["--mavlink", "/dev/ttyUSB0,0"], "baud"),
    (["--cache", "0"], "--cache"),
    (["--position-rate-hz", "nan"], "--position-rate-hz"),
    (["--position-rate-hz", "-1"], "--position-rate-hz"),
    (["--position-rate-hz", "inf"], "--position-rate-hz"),
    (["--status-period-s", "0"], "--status-period-s"),
    (["--status-period-s", "nan"], "--status-period-s"),
    (["--signing-key", "/nonexistent/key"], "--signing-key"),
])
def test_bad_flags_exit_2_with_one_line(flags: list[str], words: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*flags, "--connect", "tcp/127.0.0.1:1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("rssiloc ingest: error: ") and words in err, err


@pytest.mark.timeout(10)
def test_empty_signing_key_file_refused_before_the_session(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    key = tmp_path / "key"
    key.write_text("  \n")
    assert main(["--signing-key", str(key), "--connect", "tcp/127.0.0.1:1"]) == 2
    assert "empty" in capsys.readouterr().err


def test_default_mavlink_listens_on_loopback_only() -> None:
    parser = build_parser()
    assert parser.parse_args([]).mavlink == "udpin:127.0.0.1:14550"
    assert "loopback" in parser.format_help()

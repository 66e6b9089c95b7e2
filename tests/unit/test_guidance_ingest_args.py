"""Issue 15 item 3: ingest's command flags are checked before any session: a tlog refuses --accept-commands (exit 2,
one line), bad ids and timeouts too. Issue 24 item 1: --accept-commands without the fence or the altitude band exits
2 naming the missing flag; the envelope flags without --accept-commands too."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from rssiloc.services.ingest.__main__ import build_parser, main
from rssiloc.services.ingest.options import check
from tests.support.fences import write_box

UDP = "udpin:127.0.0.1:14550"  # checked, never opened: every case fails before anything opens
ENV = ["--fence", "FENCE", "--alt-min-m", "20", "--alt-max-m", "100", "--insecure-commands"]
BAND = ENV[:6]


def refused(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own errors (a type or a choice) exit through one_line_errors
        return int(exc.code or 0)


@pytest.mark.parametrize(("flags", "says"), [
    (["TLOG", "--accept-commands"], "is a recording, not a link to an autopilot"),
    ([UDP, "--accept-commands"], "--accept-commands needs --fence"),
    ([UDP, "--accept-commands", "--fence", "FENCE"], "--accept-commands needs --alt-min-m"),
    ([UDP, "--accept-commands", "--fence", "FENCE", "--alt-min-m", "20"], "--accept-commands needs --alt-max-m"),
    ([UDP, "--accept-commands", *ENV[:2], "--alt-min-m", "50", "--alt-max-m", "40", ENV[-1]],
     "is above --alt-max-m 40"),
    ([UDP, "--accept-commands", "--fence", "MISSING", *ENV[2:]], "--fence: fence"),
    ([UDP, "--accept-commands", *BAND], "--accept-commands needs --command-key FILE"),  # issue 24 item 2
    ([UDP, "--accept-commands", *ENV, "--command-key", "KEY"], "--insecure-commands: not with --command-key"),
    ([UDP, "--accept-commands", *BAND, "--command-key", "MISSING"], "--command-key "),
    ([UDP, "--insecure-commands"], "--insecure-commands: only with --accept-commands"),
    ([UDP, "--command-key", "KEY"], "--command-key: only with --accept-commands"),
    ([UDP, "--fence", "FENCE"], "--fence: only with --accept-commands"),
    ([UDP, "--airframe", "multirotor"], "--airframe: only with --accept-commands"),
    ([UDP, "--accept-commands", *ENV, "--command-rate-hz", "0"], "--command-rate-hz: "),
    (["tcp:127.0.0.1:5760", "--accept-commands", *ENV, "--autopilot-address", "127.0.0.1:14555"],
     "--autopilot-address: only on a UDP link"),  # issue 24 item 3
    (["/dev/ttyUSB0,57600", "--accept-commands", *ENV, "--autopilot-may-move"], "--autopilot-may-move: only on a UDP"),
    ([UDP, "--accept-commands", *ENV, "--autopilot-address", "localhost:14555"], "invalid address 'localhost:14555'"),
    ([UDP, "--accept-commands", *ENV, "--autopilot-address", "127.0.0.1:0"], "invalid address '127.0.0.1:0'"),
    ([UDP, "--autopilot-may-move"], "--autopilot-may-move: only with --accept-commands"),
    ([UDP, "--accept-commands", *ENV, "--command-source", "0:190"], "invalid MAVLink ids '0:190'"),
    ([UDP, "--accept-commands", *ENV, "--command-source", "255"], "invalid MAVLink ids '255'"),
    ([UDP, "--accept-commands", *ENV, "--command-ack-timeout-s", "0"],
     "--command-ack-timeout-s 0.0: must be finite and > 0"),
    ([UDP, "--accept-commands", *ENV, "--command-max-age-s", "nan"], "--command-max-age-s nan: must be finite and > 0"),
    ([UDP, "--accept-commands", *ENV, "--goto-style", "offboard"], "invalid choice: 'offboard'"),
])
def test_command_flags_are_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], flags: list[str],
                                               says: str) -> None:
    tlog = tmp_path / "flight.tlog"
    tlog.write_bytes(b"")
    fence = write_box(tmp_path / "fence.geojson", 40.8, 29.36, 500.0)
    key = tmp_path / "command.key"
    key.write_bytes(bytes(range(32)))
    files = {"FENCE": str(fence), "KEY": str(key), "MISSING": str(tmp_path / "none")}
    conn, *rest = [files.get(f, f) for f in flags]
    assert refused(["--mavlink", str(tlog) if conn == "TLOG" else conn, *rest]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rssiloc ingest: error:") and says in err[0], err


def test_a_tlog_converts_as_before_without_accept_commands(tmp_path: Path) -> None:
    tlog = tmp_path / "flight.tlog"
    tlog.write_bytes(b"")
    check(build_parser().parse_args(["--mavlink", str(tlog)]))  # no error: reading a recording stays allowed


def test_the_envelope_flags_load_the_fence(tmp_path: Path) -> None:
    fence = write_box(tmp_path / "fence.geojson", 40.8, 29.36, 500.0)
    key = tmp_path / "command.key"
    key.write_text("a passphrase\n")
    args = build_parser().parse_args(["--mavlink", UDP, "--accept-commands", "--fence", str(fence), "--alt-min-m",
                                      "20", "--alt-max-m", "100", "--airframe", "fixed-wing", "--command-key",
                                      str(key)])
    check(args)
    assert args.command_secret == hashlib.sha256(b"a passphrase").digest()  # signing_key.py's convention
    assert (args.envelope.alt_min_m, args.envelope.alt_max_m, args.envelope.airframe.name) == (20, 100, "fixed-wing")
    assert args.envelope.fence.contains_point(40.8, 29.36) and not args.envelope.fence.contains_point(40.81, 29.36)

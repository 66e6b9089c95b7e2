"""Every command's flags are checked before any session opens or file is touched (exit 2, one line,
no traceback); every subcommand answers --help.

The services' flags go to real processes (the proof that no session opened is that the process returned at all); the
offline commands' (estimate, report) run in this process (tests/support/cli_run.py: their interpreter's start-up was
most of the time), with one case each through the console entry. Each command's --help through the console entry is
tests/integration/test_cli.py::test_help."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from rssiloc.services.cli import COMMANDS
from tests.harness import REPO, child_env, free_port
from tests.support.cli_run import run_in_process

pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]
# a client session towards a router that does not exist (nowhere()) waits for it forever: a command that returns
# exit 2 at all refused its flags before any session (no wall-clock bound: a loaded machine is slow, not wrong)
RETURNS_S = 120.0


def rssiloc(*argv: str) -> tuple[subprocess.CompletedProcess[str], float]:
    t0 = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "rssiloc", *argv], cwd=REPO, env=child_env(),
                          capture_output=True, text=True, timeout=RETURNS_S, stdin=subprocess.DEVNULL)
    return done, time.monotonic() - t0


def assert_one_line_exit_2(done: subprocess.CompletedProcess[str], secs: float, prog: str) -> None:
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and done.stderr.startswith(f"rssiloc {prog}: error: "), done.stderr
    assert "Traceback" not in done.stderr and done.stdout == ""
    print(f"rssiloc {prog}: exit 2 in {secs:.1f} s")


def test_every_subcommand_answers_help() -> None:
    for name in COMMANDS:
        done = run_in_process(name, "--help")
        assert done.returncode == 0, (name, done.stderr)
        assert done.stdout.startswith(f"usage: rssiloc {name}"), name


def nowhere() -> list[str]:
    """Client mode towards a port nobody listens on: opening a session would wait for that router forever."""
    return ["--mode", "client", "--connect", f"tcp/127.0.0.1:{free_port()}", "--no-multicast-scouting"]


@pytest.mark.parametrize("flags", [["--vehicle", "a/b"], ["--instance", "**"], ["--vehicle", "alive"],
                                   ["--speed", "nan"], ["--speed", "0"], ["--duration", "inf"], ["--seed", "-1"],
                                   ["--start-time", "2200-01-01T00:00:00Z"], ["--start-time", "yesterday"],
                                   ["--scenario", "mars"], ["--tlog", "/no/such/dir/f.tlog"]])
def test_simulate_bad_flags_exit_2_before_any_session(flags: list[str]) -> None:
    done, secs = rssiloc("simulate", *flags, *nowhere())
    assert_one_line_exit_2(done, secs, "simulate")


def test_simulate_never_overwrites_a_tlog(tmp_path: Path) -> None:
    tlog = tmp_path / "flight.tlog"
    tlog.write_bytes(b"a recording")
    done, secs = rssiloc("simulate", "--tlog", str(tlog), "--max", *nowhere())
    assert_one_line_exit_2(done, secs, "simulate")
    assert "exists" in done.stderr and tlog.read_bytes() == b"a recording"


@pytest.mark.parametrize("flags", [["--speed", "nan"], ["--speed", "0"], ["--timeout", "inf"], ["--seed", "-3"],
                                   ["--scenario", "mars"], ["--out-dir", "README.md"]])
def test_demo_bad_flags_exit_2_before_anything_starts(flags: list[str]) -> None:
    done, secs = rssiloc("demo", *flags)
    assert_one_line_exit_2(done, secs, "demo")


def offline(*argv: str) -> tuple[subprocess.CompletedProcess[str], float]:
    """An offline command in this process, and how long it took."""
    t0 = time.monotonic()
    done = run_in_process(*argv)
    return done, time.monotonic() - t0


@pytest.mark.parametrize("command", ["estimate", "report"])
@pytest.mark.parametrize("flags", [["--p0", "nan"], ["--d0", "inf"], ["--n-prior", "nan"], ["--every", "0"],
                                   ["--beacon", "0,nan,29"], ["--tx-height", "nan"]])
def test_offline_bad_flags_exit_2(command: str, flags: list[str], tmp_path: Path) -> None:
    csv = tmp_path / "f.csv"
    csv.write_text("time_s,lat,lon,alt_m,channel,rssi_dbm\n1,40.8,29.3,100,0,-60\n")
    done, secs = offline(command, str(csv), *flags)
    assert_one_line_exit_2(done, secs, command)
    assert not (tmp_path / "report.html").exists()


@pytest.mark.parametrize("command", ["estimate", "report"])
def test_offline_bad_flags_exit_2_through_the_console_entry(command: str, tmp_path: Path) -> None:
    csv = tmp_path / "f.csv"
    csv.write_text("time_s,lat,lon,alt_m,channel,rssi_dbm\n1,40.8,29.3,100,0,-60\n")
    done, secs = rssiloc(command, str(csv), "--p0", "nan")
    assert_one_line_exit_2(done, secs, command)
    assert not (tmp_path / "report.html").exists()


def test_estimate_exit_status_says_whether_an_estimate_was_made(tmp_path: Path) -> None:
    csv = tmp_path / "f.csv"
    csv.write_text("time_s,lat,lon,alt_m,channel,rssi_dbm\n1,40.8,29.3,100,0,-60\n")
    done, _ = offline("estimate", str(csv))
    assert done.returncode == 1 and "no ml estimate for channel 0" in done.stderr
    done, _ = offline("estimate", "--help")
    assert "exit status: 0 at least one estimate; 1 no estimate" in done.stdout


def test_demo_never_overwrites_a_recording(tmp_path: Path) -> None:
    from rssiloc.services.demo import free_name

    assert free_name(tmp_path, "flight", ".mcap") == tmp_path / "flight.mcap"
    (tmp_path / "flight.mcap").write_bytes(b"first")
    (tmp_path / "flight-1.mcap").write_bytes(b"second")
    assert free_name(tmp_path, "flight", ".mcap") == tmp_path / "flight-2.mcap"

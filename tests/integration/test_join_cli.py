"""`rssiloc join` as a user runs it (issue 26 item 7): a real ArduCopter SITL DataFlash log (tests/data) and an
rtl_power CSV logged on another host's clock (37.4 s behind, stamped in UTC+02:00 local time; seeded synthetic
readings of a transmitter 134 m from the survey's centre) -> a CSV with the clock offset estimated and stated,
which `rssiloc estimate` then locates; OUT is never overwritten; bad input is one line and exit 2 (in this process,
tests/support/cli_run.py: eight interpreters' start-up was most of that test's time; one case through the console
entry)."""

from __future__ import annotations

import json
import subprocess
import sys
from datetime import timedelta, timezone
from pathlib import Path

import pytest

from rssiloc.services.runtime.geo.frame import geodesic_distance_m
from tests.harness import REPO, child_env
from tests.support.cli_run import run_in_process
from tests.support.rtl_power_synth import BIN, rtl_power_log

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]
OFFSET_S = 37.4
LOCAL = timezone(timedelta(hours=2))
CONSOLE_CASE = "overlap"  # the bad input that goes through the console entry; the others run in this process


def run(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rssiloc", *argv], cwd=REPO, env=child_env(), capture_output=True,
                          text=True, timeout=100, stdin=subprocess.DEVNULL)


def test_a_dataflash_track_and_an_rtl_power_log_join_and_locate(tmp_path: Path) -> None:
    scan, out = tmp_path / "scan.csv", tmp_path / "joined.csv"
    tx = rtl_power_log(scan, OFFSET_S, LOCAL)
    res = run("join", str(BIN), str(scan), "--channel", "0=433.92M:20k", "--timezone", "+02:00", "-o", str(out),
              "--json")
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout)
    assert abs(info["offset_s"] - (OFFSET_S + 0.5)) <= 3.0 and info["offset_source"] == "estimated"
    assert info["track_clock"] == "GPS time (UTC)" and info["joined"] >= 0.95 * info["readings"]
    assert "clock offset +" in res.stderr
    header = out.read_text().splitlines()[0]
    assert header == "time_s,lat,lon,alt_m,channel,rssi_dbm,roll_deg,pitch_deg,yaw_deg"
    est = run("estimate", str(out), "--json")
    assert est.returncode == 0, est.stderr
    (e,) = json.loads(est.stdout)["estimates"]
    err = geodesic_distance_m(e["lat"], e["lon"], *tx)
    print(f"offset {info['offset_s']:+.2f} s (truth {OFFSET_S} s + 0.5 s of stamping), estimate {err:.1f} m off")
    assert err < 40.0

    before = out.read_bytes()
    again = run("join", str(BIN), str(scan), "--channel", "0=433.92M:20k", "-o", str(out))
    assert again.returncode == 2 and "refusing to overwrite" in again.stderr and out.read_bytes() == before


def test_bad_input_is_one_line_and_exit_2(tmp_path: Path) -> None:
    scan = tmp_path / "scan.csv"
    scan.write_text("2020-01-01, 00:00:00, 433900000, 433940000, 10000.00, 4096, -50, -50, -50, -50\n" * 20)
    for argv, says in (
        (["join", str(BIN), str(scan), "-o", str(tmp_path / "a.csv")], "--channel"),
        (["join", str(BIN), str(scan), "--channel", "0=433.92M:20k", "-o", str(tmp_path / "b.csv")], "overlap"),
        (["join", str(tmp_path / "none.bin"), str(scan), "-o", str(tmp_path / "c.csv")], "none.bin"),
        (["join", str(BIN), str(scan), "--channel", "9=1G:1k", "-o", str(tmp_path / "d.csv")], "channel"),
        (["join", str(BIN), str(scan), "--timezone", "Mars/Olympus", "-o", str(tmp_path / "e.csv")], "time zone"),
        (["join", str(BIN), str(scan), "--clock-offset-s", "nan", "-o", str(tmp_path / "f.csv")], "finite"),
        (["join", str(BIN), str(scan), "--max-offset-s", "1e9", "-o", str(tmp_path / "g.csv")], "search window"),
        (["join", str(BIN), str(scan), "--channel", "0=915M:20k", "-o", str(tmp_path / "h.csv")], "covers"),
    ):
        res = (run if says == CONSOLE_CASE else run_in_process)(*argv)
        assert res.returncode == 2, (argv, res.stderr)
        assert says in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert not list(tmp_path.glob("?.csv"))

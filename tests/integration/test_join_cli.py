"""`rssiloc join` as a user runs it (issue 26 item 7): a real ArduCopter SITL DataFlash log (tests/data) and an
rtl_power CSV logged on another host's clock (37.4 s behind, stamped in UTC+02:00 local time; seeded synthetic
readings of a transmitter 134 m from the survey's centre) -> a CSV with the clock offset estimated and stated,
which `rssiloc estimate` then locates; OUT is never overwritten; bad input is one line and exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pytest

from rssiloc.services.offline.tracks import load_track
from rssiloc.services.runtime.geo import LocalFrame, geodesic_distance_m
from tests.harness import REPO, child_env

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]
BIN = REPO / "tests" / "data" / "sitl_copter_lawnmower.bin"
OFFSET_S = 37.4
TX_LOCAL_M = (120.0, -60.0)
LOCAL = timezone(timedelta(hours=2))


def run(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rssiloc", *argv], cwd=REPO, env=child_env(), capture_output=True,
                          text=True, timeout=100, stdin=subprocess.DEVNULL)


def rtl_power_log(path: Path) -> tuple[float, float]:
    """rtl_power's lines for a 433.92 MHz transmitter along the track, one per second of the SDR host's clock;
    returns the transmitter's (lat, lon)."""
    track = load_track(BIN)
    frame = LocalFrame.centred_on(track.lat, track.lon)
    rng = np.random.default_rng(7)
    lines = []
    for t_dev in np.arange(track.t_s[0] - OFFSET_S + 5.0, track.t_s[-1] - OFFSET_S - 5.0, 1.0):
        t = t_dev + OFFSET_S
        x, y = frame.to_local(np.interp(t, track.t_s, track.lat), np.interp(t, track.t_s, track.lon))
        d = float(np.sqrt((x - TX_LOCAL_M[0]) ** 2 + (y - TX_LOCAL_M[1]) ** 2 +
                          np.interp(t, track.t_s, track.rel_alt_m) ** 2))
        level = -10.0 - 25.0 * np.log10(d) + rng.normal(0.0, 4.0)
        stamp = datetime.fromtimestamp(float(np.floor(t_dev)), LOCAL).strftime("%Y-%m-%d, %H:%M:%S")
        noise = rng.normal(-85.0, 1.0, 4)
        bins = [noise[0], level, level, noise[3]]  # the band's two 10 kHz bins carry the carrier
        lines.append(f"{stamp}, 433900000, 433940000, 10000.00, 4096, " + ", ".join(f"{v:.2f}" for v in bins))
    path.write_text("\n".join(lines) + "\n")
    lat, lon = frame.to_geodetic(np.array([TX_LOCAL_M[0]]), np.array([TX_LOCAL_M[1]]))
    return float(lat[0]), float(lon[0])


def test_a_dataflash_track_and_an_rtl_power_log_join_and_locate(tmp_path: Path) -> None:
    scan, out = tmp_path / "scan.csv", tmp_path / "joined.csv"
    tx = rtl_power_log(scan)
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
        res = run(*argv)
        assert res.returncode == 2, (argv, res.stderr)
        assert says in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert not list(tmp_path.glob("?.csv"))

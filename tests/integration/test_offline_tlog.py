"""`rssiloc estimate FLIGHT.tlog`: a telemetry log gives the samples the simulator's own CSV holds, exactly."""

from __future__ import annotations

import csv
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from rssiloc.services.offline.loaders import load
from tests.harness import REPO, child_env, free_port

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]


def fly(tmp_path: Path, *extra: str) -> tuple[Path, Path]:
    tlog, csv_path = tmp_path / "f.tlog", tmp_path / "f.csv"
    sink = f"udpout:127.0.0.1:{free_port(socket.SOCK_DGRAM)}"  # nobody listens: the tlog is what we want
    run = subprocess.run([sys.executable, "-m", "rssiloc", "simulate", "--scenario", "demo", "--seed", "5",
                          "--duration", "300", "--max", "--mavlink", sink, "--tlog", str(tlog), "--csv", str(csv_path),
                          "--no-multicast-scouting", "--log-level", "WARNING", *extra],
                         cwd=REPO, env=child_env(), capture_output=True, text=True, timeout=100)
    assert run.returncode == 0, run.stderr
    return tlog, csv_path


def csv_rows(path: Path) -> dict[tuple[int, int], tuple[float, float, float]]:
    with open(path, newline="") as f:
        return {(round(float(r["time_s"]) * 1e6), int(r["channel"])): (float(r["lat"]), float(r["lon"]),
                                                                      float(r["rssi_dbm"])) for r in csv.DictReader(f)}


@pytest.mark.parametrize("onboard", [False, True], ids=["positioned-scans", "onboard-sensor"])
def test_tlog_samples_match_the_csv(tmp_path: Path, onboard: bool) -> None:
    tlog, csv_path = fly(tmp_path, *(["--onboard-sensor"] if onboard else []))
    expected = csv_rows(csv_path)
    loaded = load(tlog)
    got = {(s.t_ns // 1000, s.channel): (s.lat, s.lon, s.rssi_dbm) for s in loaded.samples}
    assert set(got) == set(expected)
    # degE7 on the wire: 1e-7 deg; the onboard variant interpolates its position from the 5 Hz fixes
    tol = 2e-6 if onboard else 1e-7
    for k, (lat, lon, rssi) in expected.items():
        g_lat, g_lon, g_rssi = got[k]
        assert abs(g_lat - lat) <= tol and abs(g_lon - lon) <= tol and g_rssi == pytest.approx(rssi, abs=0.005)

    out = subprocess.run([sys.executable, "-m", "rssiloc", "estimate", str(tlog), "--json"], cwd=REPO,
                         env=child_env(), capture_output=True, text=True, timeout=100)
    assert out.returncode == 0, out.stderr
    assert '"method": "ml"' in out.stdout

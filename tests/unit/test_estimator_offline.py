"""`rssiloc estimate FILE`: the CSV contract, glitches skipped and counted, the JSON output contract."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rssiloc.services.offline import estimate as offline
from rssiloc.services.runtime.geo.frame import geodesic_distance_m
from tests.support.synthetic import flight

TX = (69.65, 18.96)  # 69 N


def write_csv(path: Path, channels: tuple[int, ...] = (0,), glitches: bool = True, with_channel: bool = True) -> None:
    f = flight(*TX, n=600)
    head = "time_s,lat,lon,alt_m,channel,rssi_dbm,gps_fix" if with_channel else "time_s,lat,lon,alt_m,rssi_dbm"
    lines = [head]
    for t, a, o, h, r in zip(f.t_ns, f.lat, f.lon, f.rel_alt_m, f.rssi_dbm, strict=True):
        for ch in channels:
            cols = [f"{t / 1e9:.3f}", f"{a:.8f}", f"{o:.8f}", f"{h:.2f}"] + ([str(ch)] if with_channel else [])
            lines.append(",".join(cols + [f"{r:.3f}"] + (["3"] if with_channel else [])))
    if glitches:
        lines[100:100] = [
            "1714554100.0,NaN,18.9,100,0,-60,3",  # NaN
            "1714554100.0,0,0,100,0,-60,0",  # 0/0: no GPS fix
            "1714554100.0,69.6,18.9,100,0,-250,3",  # out of range RSSI
            "1714554100.0,69.6,18.9,100,0,,3",  # empty
            "garbage,row",
            "1714554100.0,91.0,18.9,100,0,-60,3",  # out of range latitude
        ]
    path.write_text("\n".join(lines) + "\n")


def test_glitchy_csv_json_contract(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "f.csv"
    write_csv(p, channels=(0, 2))
    code = offline.main([str(p), "--json", "--method", "all", "--p0", "-40", "--d0", "100", "--n", "2"])
    out, err = capsys.readouterr()
    assert code == 0
    doc = json.loads(out)  # exactly one JSON object on stdout
    assert list(doc) == ["estimates", "skipped", "rejected"] and doc["skipped"] == []
    got = {(e["channel"], e["method"]) for e in doc["estimates"]}
    assert got == {(c, m) for c in (0, 2) for m in ("ml", "svd", "paper", "paper-rms")}
    for e in doc["estimates"]:
        assert {"lat", "lon", "iteration", "iteration_error", "n_samples", "n_nodes", "p0_dbm", "n"} <= set(e)
        limit = 5.0 if e["method"] in ("svd", "ml") else 40.0
        assert float(geodesic_distance_m(e["lat"], e["lon"], *TX)) < limit
    assert "skipped 6 bad rows" in err


def test_csv_without_channel_column_self_calibrates(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "f.csv"
    write_csv(p, glitches=False, with_channel=False)
    assert offline.main([str(p), "--json", "--method", "svd"]) == 0
    doc = json.loads(capsys.readouterr().out)
    (e,) = doc["estimates"]
    assert e["channel"] == 0 and e["calibration_source"] == "self"
    assert e["p0_dbm"] == pytest.approx(-40.0, abs=0.5) and e["n"] == pytest.approx(2.0, abs=0.05)
    assert float(geodesic_distance_m(e["lat"], e["lon"], *TX)) < 5.0


def test_missing_file_and_bad_header_fail_cleanly(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert offline.main([str(tmp_path / "nope.csv")]) == 2
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    assert offline.main([str(bad)]) == 2
    assert "lacks" in capsys.readouterr().err

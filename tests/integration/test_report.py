"""`rssiloc report` on a simulated flight: the HTML, the map PNG and the GeoJSON a person (and QGIS) would open,
through the console entry; its error and --json contracts in this process (tests/support/cli_run.py: report's
interpreter start-up is 1.3 s of CPU)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rssiloc.services.simulator.api import simulate
from tests.harness import REPO, child_env
from tests.support.cli_run import run_in_process

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_report_of_a_simulated_csv(tmp_path: Path) -> None:
    result = simulate("demo", seed=3)
    csv_path, truth_path = tmp_path / "flight.csv", tmp_path / "truth.json"
    result.write_csv(csv_path)
    truth_path.write_text(json.dumps(result.truth))
    out, geo = tmp_path / "r" / "report.html", tmp_path / "r.geojson"
    run = subprocess.run([sys.executable, "-m", "rssiloc", "report", str(csv_path), "--truth", str(truth_path),
                          "--out", str(out), "--geojson", str(geo), "--log-level", "WARNING"],
                         cwd=REPO, env=child_env(), capture_output=True, text=True, timeout=100)
    assert run.returncode == 0, run.stderr

    png = out.with_suffix(".png").read_bytes()
    assert png.startswith(PNG_MAGIC) and len(png) > 50_000  # a real rendered map, not an empty canvas
    page = out.read_text()
    assert "data:image/png;base64," in page
    target = result.truth["transmitters"][0]["channel"]
    # one error row per method for the target channel, with a numeric error (the truth was known)
    estimates = page[page.index('<table id="estimates">'):]
    estimates = estimates[:estimates.index("</table>")]
    row = r"<tr><td>[\w-]+</td><td>(\d+)</td><td>([\w-]+)</td><td>[-\d.]+</td><td>[-\d.]+</td><td>([\d.]+)</td>"
    rows = re.findall(row, estimates)
    assert {(int(ch), m) for ch, m, _e in rows} == {(target, "ml"), (target, "svd"), (target, "paper")}
    assert all(float(e) < 5000 for _c, _m, e in rows)
    assert "first-loiter" in page  # the calibration came from the beacon at the first loiter

    fc = json.loads(geo.read_text())
    kinds = [f["properties"]["kind"] for f in fc["features"]]
    assert kinds.count("track") == 1 and kinds.count("truth") == 1 and "first-loiter-centre" in kinds
    finals = [f for f in fc["features"] if f["properties"]["kind"] == "estimate" and f["properties"]["final"]]
    assert {f["properties"]["method"] for f in finals} == {"ml", "svd", "paper"}
    lon, lat = fc["features"][0]["geometry"]["coordinates"][0]
    assert abs(lat - result.truth["home"]["lat"]) < 0.05 and abs(lon - result.truth["home"]["lon"]) < 0.05


def test_report_of_a_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    run = run_in_process("report", str(tmp_path / "nope.mcap"))
    assert run.returncode == 2 and "no such file" in run.stderr


def test_report_json_gives_the_final_estimates_and_their_errors(tmp_path: Path) -> None:
    result = simulate("demo", seed=3)
    csv_path, truth_path = tmp_path / "flight.csv", tmp_path / "truth.json"
    result.write_csv(csv_path)
    truth_path.write_text(json.dumps(result.truth))
    out = tmp_path / "report.html"
    run = run_in_process("report", str(csv_path), "--truth", str(truth_path), "--out", str(out), "--method", "ml",
                         "--json", "--log-level", "WARNING", "--kml", str(tmp_path / "map.kmz"),
                         "--mission", str(tmp_path / "search.plan"))
    assert run.returncode == 0, run.stderr
    doc = json.loads(run.stdout)
    assert doc["report"] == str(out) and out.is_file() and doc["every"] == 50
    (ch,) = doc["channels"]
    ml = ch["final"]["ml"]
    assert ch["channel"] == result.truth["transmitters"][0]["channel"] and ml["n_samples"] % 50 == 0
    assert 0.0 <= ml["error_m"] < 1000.0 and ml["radius95_m"] > 0.0
    assert (tmp_path / "map.kmz").read_bytes()[:2] == b"PK"  # a zip, doc.kml inside (tests/unit/test_field_files)
    plan = json.loads((tmp_path / "search.plan").read_text())
    first = plan["mission"]["items"][0]["params"]
    assert (first[4], first[5]) == pytest.approx((ml["lat"], ml["lon"]))  # the search starts at the estimate

"""`rssiloc report` as a person sees it: on a recording with samples, the
same calibration recorded twice, the truth and the planner's plans, commands and acks, the page draws ml (the
default method) with its 95% region, the other methods lighter, latitude/longitude labels, each calibration once,
the planned path and every command marked by its answer, a basemap from a tiny .mbtiles or from a tile server on
loopback, and a GeoJSON with the region polygon. Then headless Chromium renders the page: the map is there."""

from __future__ import annotations

import http.server
import json
import re
import subprocess
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import msgspec
import numpy as np
import pytest

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Calibration, GuidanceAck, GuidanceCommand, GuidancePlan, Waypoint
from rssiloc.schemas.validation import encode
from rssiloc.services.offline.loaders import load
from rssiloc.services.offline.report.data import truth_from_json
from rssiloc.services.recorder.mcap_sink import McapSink
from rssiloc.services.runtime.geo.frame import offset_deg
from rssiloc.services.simulator.api import simulate
from tests.harness import REPO, child_env
from tests.support.chromium import DevTools, screenshot
from tests.support.tiles import make_mbtiles, png_tile

# one worker for this module under make test's --dist loadgroup: otherwise each worker that ran one of its tests
# built the module-scoped flight and its report on a basemap again
pytestmark = [pytest.mark.integration, pytest.mark.timeout(180), pytest.mark.xdist_group("report-page")]
VEHICLE = "v1"
TILE_ZOOM = 15


@dataclass
class Flight:
    mcap: Path
    truth: dict[str, Any]
    target: int
    commands: list[GuidanceCommand]
    plan: GuidancePlan


def _record(path: Path, messages: list[tuple[str, Any]]) -> None:
    with McapSink(path) as sink:
        for key, msg in messages:
            sink.write(key, f"application/json;{type(msg).__name__}", encode(msg), msg.t_ns)


def build_flight(tmp: Path) -> Flight:
    result = simulate("demo", seed=3)
    csv_path = tmp / "flight.csv"
    result.write_csv(csv_path)
    samples = [msgspec.structs.replace(s, vehicle=VEHICLE) for s in load(csv_path).samples]
    truth = result.truth
    tx = truth["transmitters"][0]
    t_end = samples[-1].t_ns
    cal = Calibration(t_ns=samples[0].t_ns, vehicle=VEHICLE, channel=int(tx["channel"]), p0_dbm=float(tx["p0_dbm"]),
                      d0_m=float(tx["d0_m"]), n=float(tx["n"]), sigma_db=float(tx["sigma_db"]), n_samples=0,
                      source="manual")
    east, north = np.array([150.0, 0.0, -150.0]), np.array([0.0, 150.0, 0.0])
    lat, lon = offset_deg(float(tx["lat"]), float(tx["lon"]), east, north)
    wps = tuple(Waypoint(float(a), float(b), 40.0, 60.0) for a, b in zip(lat, lon, strict=True))
    plan = GuidancePlan(t_ns=t_end - 5 * 10**9, vehicle=VEHICLE, state="engaged", waypoints=wps, channel=0,
                        radius95_m=40.0, predicted_radius95_m=18.0)
    commands = [GuidanceCommand(t_ns=t_end - (30 - 10 * i) * 10**9, vehicle=VEHICLE, seq=i + 1, lat=w.lat, lon=w.lon,
                                rel_alt_m=40.0, loiter_radius_m=60.0, channel=0) for i, w in enumerate(wps)]
    acks = [GuidanceAck(t_ns=commands[0].t_ns + 10**8, vehicle=VEHICLE, seq=1, result="accepted",
                        command="mission-item", code=0),
            GuidanceAck(t_ns=commands[1].t_ns + 10**8, vehicle=VEHICLE, seq=2, result="rejected",
                        command="mission-item", code=1, detail="MAV_MISSION_ERROR")]
    messages: list[tuple[str, Any]] = [(keys.truth(VEHICLE), truth_from_json(truth, VEHICLE))]
    messages += [(keys.calibration(VEHICLE, cal.channel), cal)] * 2  # two estimators on one bus publish the same one
    messages += [(keys.rssi(VEHICLE, s.channel), s) for s in samples]
    messages += [(keys.guidance_plan(VEHICLE), plan)]
    messages += [(keys.guidance_command(VEHICLE), c) for c in [*commands, commands[0]]]  # one recorded twice
    messages += [(keys.guidance_ack(VEHICLE), a) for a in acks]
    messages.sort(key=lambda km: km[1].t_ns)
    mcap = tmp / "flight.mcap"
    _record(mcap, messages)
    return Flight(mcap, truth, int(tx["channel"]), commands, plan)


def run_report(flight: Flight, out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    run = subprocess.run([sys.executable, "-m", "rssiloc", "report", str(flight.mcap), "--out", str(out),
                          "--log-level", "WARNING", *extra],
                         cwd=REPO, env=child_env(), capture_output=True, text=True, timeout=150)
    assert run.returncode == 0, run.stderr
    return run


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Flight:
    return build_flight(tmp_path_factory.mktemp("flight"))


@pytest.fixture(scope="module")
def with_mbtiles(flight: Flight, tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("report")
    tiles = tmp / "area.mbtiles"
    home = flight.truth["home"]
    make_mbtiles(tiles, float(home["lat"]), float(home["lon"]), TILE_ZOOM, radius=4)
    out = tmp / "report.html"
    run_report(flight, out, "--tiles", str(tiles), "--geojson", str(tmp / "report.geojson"))
    return out


def _table(page: str, ident: str) -> list[list[str]]:
    body = page[page.index(f'<table id="{ident}">'):]
    body = body[:body.index("</table>")]
    return [re.findall(r"<td>(.*?)</td>", row) for row in re.findall(r"<tr>(<td>.*?)</tr>", body)]


def test_ml_is_drawn_by_default_with_its_region_and_lat_lon_labels(with_mbtiles: Path, flight: Flight) -> None:
    page = with_mbtiles.read_text()
    svg = page[page.index('<div id="map"'):]
    prefix = f"map-{VEHICLE}-ch{flight.target}"
    assert f'id="{prefix}-region95-ml"' in svg and f'id="{prefix}-estimate-ml"' in svg
    assert f'id="{prefix}-estimate-svd"' in svg and f'id="{prefix}-estimate-paper"' in svg  # lighter markers
    methods = [row[2] for row in _table(page, "estimates")]
    assert methods == ["ml", "svd", "paper"]
    ml = _table(page, "estimates")[0]
    assert float(ml[6]) > 0  # the 95% radius is reported
    labels = re.findall(r">\s*(\d+\.\d+°[NSEW]?)\s*<", svg)
    home = flight.truth["home"]
    lats = [float(x[:-2]) for x in labels if x.endswith("°N")]
    lons = [float(x[:-2]) for x in labels if x.endswith("°E")]
    assert len(lats) >= 2 and len(lons) >= 2
    assert min(lats) - 0.02 < home["lat"] < max(lats) + 0.02 and min(lons) - 0.02 < home["lon"] < max(lons) + 0.02


def test_each_calibration_is_one_row(with_mbtiles: Path) -> None:
    rows = _table(with_mbtiles.read_text(), "calibration")
    assert len(rows) == len({tuple(r[:-1]) for r in rows})  # no two rows alike
    manual = [r for r in rows if r[2] == "manual"]
    assert len(manual) == 1 and manual[0][-1] == "recorded"  # recorded twice, shown once


def test_the_planned_path_and_every_command_are_drawn(with_mbtiles: Path, flight: Flight) -> None:
    page = with_mbtiles.read_text()
    prefix = f"map-{VEHICLE}-ch{flight.target}"
    assert f'id="{prefix}-planned-path"' in page
    for seq, result in ((1, "accepted"), (2, "rejected"), (3, "no-ack")):
        assert page.count(f'id="{prefix}-command-{seq}-{result}"') == 1
    rows = _table(page, f"commands-{VEHICLE}")
    assert [(r[0], r[7]) for r in rows] == [("1", "accepted"), ("2", "rejected"), ("3", "no-ack")]
    assert f"{flight.commands[1].lat:.7f}" == rows[1][2]
    fc = json.loads(with_mbtiles.with_suffix(".geojson").read_text())
    path = [f for f in fc["features"] if f["properties"]["kind"] == "planned-path"]
    assert len(path) == 1 and path[0]["geometry"]["coordinates"] == [[round(w.lon, 7), round(w.lat, 7)]
                                                                     for w in flight.plan.waypoints]
    assert [f["properties"]["result"] for f in fc["features"] if f["properties"]["kind"] == "command"] == \
        ["accepted", "rejected", "no-ack"]


def test_mbtiles_basemap_and_geojson_region(with_mbtiles: Path, flight: Flight) -> None:
    page = with_mbtiles.read_text()
    assert f'id="map-{VEHICLE}-ch{flight.target}-basemap"' in page and "Basemap: test tiles" in page
    fc = json.loads(with_mbtiles.with_suffix(".geojson").read_text())
    regions = [f for f in fc["features"] if f["properties"]["kind"] == "region95"]
    ml = [f for f in regions if f["properties"]["method"] == "ml"]
    assert len(ml) == 1 and ml[0]["properties"]["primary"] and ml[0]["geometry"]["type"] in ("Polygon", "MultiPolygon")
    polygons = ml[0]["geometry"]["coordinates"]
    for ring in ([polygons[0]] if ml[0]["geometry"]["type"] == "Polygon" else [p[0] for p in polygons]):
        a = np.asarray(ring[0] if isinstance(ring[0][0], list) else ring)
        assert (a[0] == a[-1]).all() and 0.5 * np.sum(a[:-1, 0] * a[1:, 1] - a[1:, 0] * a[:-1, 1]) > 0
    text = with_mbtiles.with_suffix(".geojson").read_text()
    assert not re.search(r"\d\.\d{8,}", text)  # every number rounded to at most 7 decimals (coordinates: 1e-7 deg)


class _Tiles(http.server.BaseHTTPRequestHandler):
    agents: ClassVar[list[str]] = []

    def do_GET(self) -> None:
        type(self).agents.append(self.headers.get("User-Agent", ""))
        _z, x, y = (int(p) for p in self.path.strip("/").removesuffix(".png").split("/"))
        body = png_tile(x, y)
        self.send_response(200)
        self.send_header("Content-Type", "image/png")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, format: str, *args: object) -> None:
        pass


def test_tiles_url_template_from_a_local_server(flight: Flight, tmp_path: Path) -> None:
    class Handler(_Tiles):
        agents: ClassVar[list[str]] = []

    handler = Handler
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        template = f"http://127.0.0.1:{server.server_address[1]}/{{z}}/{{x}}/{{y}}.png"
        out = tmp_path / "report.html"
        run_report(flight, out, "--tiles", template, "--tile-cache", str(tmp_path / "cache"))
    finally:
        server.shutdown()
        server.server_close()
        thread.join(5)
    assert handler.agents and all(a.startswith("rssiloc/") for a in handler.agents)
    page = out.read_text()
    assert f'id="map-{VEHICLE}-ch{flight.target}-basemap"' in page and "tiles: 127.0.0.1" in page
    assert any((tmp_path / "cache").rglob("*.tile"))


def test_offline_by_default_and_a_dead_tile_server_is_not_required(flight: Flight, tmp_path: Path) -> None:
    out = tmp_path / "report.html"
    run = run_report(flight, out, "--tiles", "http://127.0.0.1:9/{z}/{x}/{y}.png", "--tile-cache",
                     str(tmp_path / "cache"))
    assert "basemap" in run.stderr  # said so, once per tile tried, and went on
    page = out.read_text()
    assert "-basemap" not in page and "region95-ml" in page


MEASURE = """(() => {
  const box = (el) => { if (!el) return null; const r = el.getBoundingClientRect();
                        return [r.left + scrollX, r.top + scrollY, r.width, r.height]; };
  const svg = document.querySelector('#map svg');
  return JSON.stringify({
    map: box(svg),
    region: box(document.querySelector('#map [id$="-region95-ml"]')),
    planned: box(document.querySelector('#map [id$="-planned-path"]')),
    basemap: box(document.querySelector('#map [id$="-basemap"]')),
    texts: svg ? [...svg.querySelectorAll('text')].map(t => t.textContent.trim()) : [],
  });
})()"""


def test_chromium_renders_the_map(with_mbtiles: Path, tmp_path: Path) -> None:
    tools = DevTools(tmp_path / "profile")
    try:
        session = tools.open_page(with_mbtiles.resolve().as_uri(), 1500, 1000)
        got = json.loads(tools.call("Runtime.evaluate", {"expression": MEASURE, "returnByValue": True},
                                    session)["result"]["value"])
        assert got["map"] is not None and got["map"][2] > 800 and got["map"][3] > 400, got["map"]
        for part in ("region", "planned", "basemap"):  # laid out, with a size, inside the map
            box = got[part]
            assert box is not None and box[2] > 2 and box[3] > 2, (part, box)
            assert got["map"][0] <= box[0] and box[0] + box[2] <= got["map"][0] + got["map"][2] + 1, (part, box)
        assert any(t.endswith("°N") for t in got["texts"]) and any(t.endswith("°E") for t in got["texts"])
        page = screenshot(tools, session, got["map"])
        white = np.all(page > 245, axis=2)
        assert white.mean() < 0.8  # the map is drawn, not a blank page
        assert len(np.unique(page.reshape(-1, 3), axis=0)) > 200  # track, basemap, markers: many colours
        r = got["region"]
        region = screenshot(tools, session, [r[0] - 2, r[1] - 2, r[2] + 4, r[3] + 4])
        green = np.abs(region - np.array([0x2C, 0xA0, 0x2C])).max(axis=2) < 40  # ml's colour, the region's edge
        assert green.sum() > 20, green.sum()
    finally:
        tools.close()

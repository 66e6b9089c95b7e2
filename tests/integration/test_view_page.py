"""`rssiloc view`'s browser map and its two Foxglove subprotocols (issue 26 item 5), on a real process and a loopback
router: the test publishes a track, an estimate and a plan that marks its channel found; the view's port serves
the page (no external URL in it) and /state.json (what was published, the 95% ellipse, the found state, the fence);
an independent client (tests/support/foxglove_ws.py) receives the LocationFix of the position and of the estimate
offering only `foxglove.sdk.v1` and offering only `foxglove.websocket.v1` (Lichtblick's); headless Chromium draws
the track and the region (pixels checked where the page says it drew them; the screenshot is in the test's tmp_path).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from pyproj import Geod

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Estimate, GuidancePlan, ServiceStatus, VehiclePosition, Waypoint
from rssiloc.services.runtime.bus.processes import Proc
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.foxglove import topics
from rssiloc.services.runtime.foxglove.geojson import CHI2_2_95, lonlat_offset
from tests.harness import LocalBus, Waiter, free_port, local_bus, wait_until
from tests.support.foxglove_ws import FoxgloveClient, Received
from tests.support.tiles import colour_of, make_mbtiles, png_tile
from tests.support.view_page import assert_track_and_region, get, render

# one worker for this module under make test's --dist loadgroup: otherwise each worker that ran one of its tests
# built the module-scoped bus with its view server and published flight again
pytestmark = [pytest.mark.integration, pytest.mark.timeout(180), pytest.mark.xdist_group("view-page")]
T0 = 1_760_000_000_000_000_000
TRACK = [(29.300 + 0.0004 * i, 40.800 + 0.00002 * i) for i in range(30)]  # ~1 km east, 34 m apart
ESTIMATE = Estimate(t_ns=T0 + 30_000_000_000, vehicle="v1", channel=0, site="gcs", method="ml", lat=40.8025,
                    lon=29.3135, n_samples=150, iteration=3, cov_ee_m2=900.0, cov_en_m2=100.0, cov_nn_m2=400.0,
                    radius95_m=70.0)
PLAN = GuidancePlan(t_ns=T0 + 30_000_000_000, vehicle="v1", state="found", found=(0,), channel=0, radius95_m=70.0,
                    waypoints=(Waypoint(lat=40.8030, lon=29.3100, rel_alt_m=60.0, loiter_radius_m=40.0),))
FENCE = {"type": "Polygon", "coordinates": [[[29.298, 40.797], [29.320, 40.797], [29.320, 40.806],
                                             [29.298, 40.806], [29.298, 40.797]]]}
GEOD = Geod(ellps="WGS84")
DEG = 1e-7  # what the map says is what was published, to GeoJSON's rounding


@dataclass
class Live:
    port: int
    view: Proc
    bus: LocalBus
    fence: Path

    def get(self, path: str) -> tuple[int, str, bytes]:
        return get(self.port, path)


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Live]:
    tmp = tmp_path_factory.mktemp("view_page")
    fence = tmp / "fence.geojson"
    fence.write_text(json.dumps(FENCE))
    with local_bus(tmp) as bus:
        port = free_port()
        view = bus.start("view", "rssiloc", "view", "--port", str(port), "--fence", str(fence),
                         "--status-period-s", "0.2")
        bus.wait_alive("view", proc=view)
        me = Bus(bus.session)
        status = Waiter()
        me.subscribe(keys.status("all", "view"), ServiceStatus, status)
        for i, (lon, lat) in enumerate(TRACK):
            me.publish(keys.position("v1"), VehiclePosition(T0 + i * 1_000_000_000, "v1", lat, lon, 160.0, 60.0,
                                                            ve_mps=34.0, heading_deg=88.0))
        me.publish(keys.estimate("v1", 0, "gcs"), ESTIMATE)
        me.publish(keys.guidance_plan("v1"), PLAN)
        n = len(TRACK) + 2
        assert status.wait(lambda: any(m.counters.get("received", 0) >= n for _k, m in status.items), 60), \
            view.log()[-3000:]

        def taken() -> bool:  # "received" counts the statuses too: the map itself says when all of it is in
            doc = json.loads(get(port, "/state.json")[2])
            return bool(doc["estimates"] and doc["vehicles"] and doc["vehicles"][0]["plan"]
                        and len(doc["vehicles"][0]["track"]) == len(TRACK))

        wait_until(taken, 30, "the view's map did not take the track, the estimate and the plan", watch=[view])
        yield Live(port, view, bus, fence)
        assert view.stop() == 0, view.log()[-3000:]
        assert "Traceback" not in view.log(), view.log()[-3000:]


def test_the_page_is_served_and_needs_nothing_else(live: Live) -> None:
    code, kind, body = live.get("/")
    assert code == 200 and kind.startswith("text/html"), (code, kind)
    assert b"<canvas" in body and b"state.json" in body
    assert re.search(rb"""(src|href)\s*=\s*["']?(https?:)?//""", body) is None  # no CDN, no tile server
    assert f"live map on http://127.0.0.1:{live.port}/" in live.view.log()
    code, kind, body = live.get("/nothing-here")
    assert code == 404 and b"/state.json" in body


def test_state_json_is_what_was_published(live: Live) -> None:
    code, kind, body = live.get("/state.json")
    assert code == 200 and kind == "application/json"
    doc = json.loads(body)
    (v1,) = doc["vehicles"]
    assert len(v1["track"]) == len(TRACK)  # 34 m apart: every fix is a track point
    for (lon, lat), got in zip(TRACK, v1["track"], strict=True):
        assert abs(got[0] - lon) <= DEG and abs(got[1] - lat) <= DEG
    assert abs(v1["position"]["lon"] - TRACK[-1][0]) <= DEG and v1["position"]["heading_deg"] == 88.0
    assert v1["plan"]["state"] == "found" and v1["plan"]["found"] == [0]
    (est,) = doc["estimates"]
    assert abs(est["lat"] - ESTIMATE.lat) <= DEG and abs(est["lon"] - ESTIMATE.lon) <= DEG
    assert est["found"] and est["radius95_m"] == 70.0 and est["region"]["shape"] == "ellipse"
    cov = np.array([[900.0, 100.0], [100.0, 400.0]])
    for lon, lat in est["region"]["geometry"]["coordinates"][0]:
        d = np.array(lonlat_offset(ESTIMATE.lon, ESTIMATE.lat, lon, lat))
        assert float(d @ np.linalg.solve(cov, d)) == pytest.approx(CHI2_2_95, rel=0.02)
    assert doc["fence"]["features"][0]["geometry"] == FENCE


@pytest.mark.parametrize("subprotocol", ["foxglove.sdk.v1", "foxglove.websocket.v1"])
def test_each_subprotocol_receives_location_fixes(live: Live, subprotocol: str) -> None:
    wanted = {topics.position("v1"), topics.estimate("v1", 0, "gcs", "ml")}

    def enough(got: list[Received]) -> bool:
        return wanted <= {r.topic for r in got if r.schema_name == "foxglove.LocationFix"}

    with FoxgloveClient(f"ws://127.0.0.1:{live.port}", subprotocols=[subprotocol]) as client:
        assert client.subprotocol == subprotocol
        assert client.server_info["name"].startswith("rssiloc view")
        got = client.collect(enough, timeout=30, wanted=lambda ch: ch["topic"] in wanted)  # sent again on subscribe
    fixes = {r.topic: r.decoded for r in got}
    pos, est = fixes[topics.position("v1")], fixes[topics.estimate("v1", 0, "gcs", "ml")]
    assert abs(pos.longitude - TRACK[-1][0]) <= DEG and abs(pos.latitude - TRACK[-1][1]) <= DEG
    assert abs(est.latitude - ESTIMATE.lat) <= DEG and abs(est.longitude - ESTIMATE.lon) <= DEG
    assert list(est.position_covariance)[:2] == [900.0, 100.0]


def test_chromium_draws_the_track_and_the_region(live: Live, tmp_path: Path) -> None:
    got, page = render(live.port, live.view, tmp_path)
    assert "found" in got["text"] and "v1" in got["text"]
    assert_track_and_region(got, page, min_track_points=len(TRACK) // 2)
    (region,) = got["map"]["regions"]
    assert (region["channel"], region["method"]) == (0, "ml")
    first, last = got["map"]["track"][0], got["map"]["track"][-1]
    _az, _back, metres = GEOD.inv(*TRACK[0], *TRACK[-1])
    bar = got["map"]["scaleBar"]  # its pixels per metre are the map's, to Mercator's scale change over 1 km
    assert bar["px"] / bar["m"] == pytest.approx(math.dist(first, last) / metres, rel=0.01), bar


def test_a_basemap_from_an_mbtiles_file(live: Live, tmp_path: Path) -> None:
    z, radius = 16, 5
    mbtiles = tmp_path / "area.mbtiles"
    make_mbtiles(mbtiles, 40.8015, 29.309, z, radius=radius)
    port = free_port()
    view = live.bus.start("view-tiles", "rssiloc", "view", "--port", str(port), "--fence", str(live.fence),
                          "--tiles", str(mbtiles), "--instance", "view-tiles")
    live.bus.wait_alive("view", count=2, proc=view)
    wait_until(lambda: len(json.loads(get(port, "/state.json")[2])["estimates"]) == 1, 30,
               "the second view did not get the estimate from the publishers' caches", watch=[view])
    doc = json.loads(get(port, "/state.json")[2])
    assert doc["basemap"] == {"url": "tiles/{z}/{x}/{y}", "attribution": "test tiles", "min_zoom": z, "max_zoom": z}
    n = 2**z
    x0, y0 = int((29.309 + 180) / 360 * n), int((1 - math.asinh(math.tan(math.radians(40.8015))) / math.pi) / 2 * n)
    assert get(port, f"/tiles/{z}/{x0}/{y0}") == (200, "image/png", png_tile(x0, y0))
    for missing in (f"/tiles/{z}/{x0 + radius + 1}/{y0}", f"/tiles/{z - 1}/0/0", f"/tiles/{z}/{n}/0", "/tiles/x/1/2"):
        assert get(port, missing)[0] == 404, missing
    got, page = render(port, view, tmp_path, tiles=True)
    m = got["map"]
    assert m["tiles"]["zoom"] == z and m["tiles"]["wanted"] >= 2, m["tiles"]  # zoomed past z: its tiles enlarged
    checked = 0
    for px, py in ((1150, 300), (1150, 600), (700, 740), (500, 160), (300, 600)):  # the plain background, no feature
        wx = m["view"]["cx"] + (px + 0.5 - 600) / m["view"]["scale"]
        wy = m["view"]["cy"] + (py + 0.5 - 400) / m["view"]["scale"]
        fx, fy = wx * n, wy * n
        if min(fx % 1, 1 - fx % 1, fy % 1, 1 - fy % 1) * m["view"]["scale"] / n < 2:
            continue  # within 2 px of a tile's edge: smoothed
        assert np.abs(page[py, px] - np.array(colour_of(int(fx), int(fy)))).max() <= 3, (px, py, page[py, px])
        checked += 1
    assert checked >= 3
    assert view.stop() == 0, view.log()[-3000:]
    assert "basemap tiles:" in view.log() and "read" in view.log()

"""The report's basemap: a tiny generated .mbtiles (TMS rows flipped) and a URL template fetched
from a local HTTP server (never the internet): the warped basemap shows, at a known point, the tile that holds it;
fetches say who they are and are cached; a source that fails is never required."""

from __future__ import annotations

import hashlib
import http.server
import sqlite3
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rssiloc.services.offline.report.basemap import choose_zoom, warp
from rssiloc.services.runtime.geo.frame import LocalFrame
from rssiloc.services.runtime.geo.tiles import USER_AGENT, MBTiles, UrlTiles, decode_tile, open_tiles
from tests.support.tiles import colour_of, make_mbtiles, png_tile, xyz_tile

pytestmark = pytest.mark.timeout(60)
LAT, LON, ZOOM = 40.8075, 29.3643, 15










def _pixel_at(bm_image: np.ndarray, extent: tuple[float, float, float, float], x: float, y: float) -> np.ndarray:
    h, w = bm_image.shape[:2]
    col = int((x - extent[0]) / (extent[1] - extent[0]) * w)
    row = int((extent[3] - y) / (extent[3] - extent[2]) * h)
    return bm_image[row, col]


def test_mbtiles_basemap_shows_the_tile_that_holds_a_known_point(tmp_path: Path) -> None:
    path = tmp_path / "tiny.mbtiles"
    make_mbtiles(path, LAT, LON, ZOOM)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    source = open_tiles(str(path))
    assert isinstance(source, MBTiles) and (source.min_zoom, source.max_zoom) == (ZOOM, ZOOM)
    assert source.attribution == "test tiles"
    frame = LocalFrame(LAT + 0.001, LON - 0.002)
    xlim, ylim = (-600.0, 600.0), (-500.0, 500.0)
    zoom = choose_zoom(frame, xlim, ylim, 800, source.min_zoom, source.max_zoom)
    assert zoom == ZOOM
    bm = warp(frame, xlim, ylim, 800, zoom, source.tile)
    source.close()
    assert bm.tiles_used > 0 and bm.tiles_missing == 0 and bm.image.shape == (667, 800, 4)
    for dlat, dlon in ((0.0, 0.0), (0.002, 0.003), (-0.003, -0.004)):
        kx, ky = frame.to_local([LAT + dlat], [LON + dlon])
        tx, ty = xyz_tile(LAT + dlat, LON + dlon, ZOOM)
        assert tuple(_pixel_at(bm.image, bm.extent, float(kx[0]), float(ky[0]))[:3]) == colour_of(tx, ty)
    assert hashlib.sha256(path.read_bytes()).hexdigest() == digest  # opened read-only: the file is untouched


def test_vector_or_broken_mbtiles_is_a_clear_error(tmp_path: Path) -> None:
    vector = tmp_path / "vector.mbtiles"
    make_mbtiles(vector, LAT, LON, 10, radius=0, fmt="pbf")
    with pytest.raises(ValueError, match="vector tiles"):
        open_tiles(str(vector))
    junk = tmp_path / "junk.mbtiles"
    junk.write_bytes(b"not a database at all" * 10)
    with pytest.raises(ValueError, match="not an MBTiles"):
        open_tiles(str(junk))
    with pytest.raises(ValueError, match="no such file"):
        open_tiles(str(tmp_path / "missing.mbtiles"))
    with pytest.raises(ValueError, match="needs"):
        open_tiles("https://tiles.example/{z}/{x}.png")
    with pytest.raises(ValueError, match="http"):
        open_tiles("ftp://tiles.example/{z}/{x}/{y}.png")


class _TileHandler(http.server.BaseHTTPRequestHandler):
    requests: ClassVar[list[tuple[str, str]]] = []

    def do_GET(self) -> None:
        type(self).requests.append((self.path, self.headers.get("User-Agent", "")))
        parts = self.path.strip("/").removesuffix(".png").split("/")
        if len(parts) != 3 or parts[0] == "404":
            self.send_error(404)
            return
        body = png_tile(int(parts[1]), int(parts[2]))
        self.send_response(200)
        self.send_header("Content-Type", "image/png")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, format: str, *args: object) -> None:
        pass


@pytest.fixture
def tile_server() -> Iterator[tuple[str, type[_TileHandler]]]:
    handler = type("Handler", (_TileHandler,), {"requests": []})
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}", handler
    finally:
        server.shutdown()
        server.server_close()
        thread.join(5)


def test_url_template_fetches_with_a_user_agent_and_caches(tmp_path: Path,
                                                           tile_server: tuple[str, type[_TileHandler]]) -> None:
    base, handler = tile_server
    template = base + "/{z}/{x}/{y}.png"
    frame = LocalFrame(LAT, LON)
    xlim, ylim = (-400.0, 400.0), (-400.0, 400.0)
    source = open_tiles(template, tmp_path / "cache")
    assert isinstance(source, UrlTiles)
    bm = warp(frame, xlim, ylim, 400, ZOOM, source.tile)
    assert bm.tiles_used == len(handler.requests) > 0 and bm.tiles_missing == 0
    assert all(ua == USER_AGENT and ua.startswith("rssiloc/") for _path, ua in handler.requests)
    tx, ty = xyz_tile(LAT, LON, ZOOM)
    assert (f"/{ZOOM}/{tx}/{ty}.png", USER_AGENT) in handler.requests
    assert tuple(_pixel_at(bm.image, bm.extent, 0.0, 0.0)[:3]) == colour_of(tx, ty)
    fetched = len(handler.requests)
    again = open_tiles(template, tmp_path / "cache")  # a second report: every tile from the cache
    bm2 = warp(frame, xlim, ylim, 400, ZOOM, again.tile)
    assert len(handler.requests) == fetched and again.counters == {"cached": fetched}
    np.testing.assert_array_equal(bm.image, bm2.image)


def test_a_failing_tile_server_is_never_required(tmp_path: Path, tile_server: tuple[str, type[_TileHandler]]) -> None:
    base, handler = tile_server
    source = open_tiles(base + "/404/{z}/{x}/{y}.png", tmp_path / "cache")
    frame = LocalFrame(LAT, LON)
    bm = warp(frame, (-2000.0, 2000.0), (-2000.0, 2000.0), 300, ZOOM, source.tile)
    assert bm.tiles_used == 0 and bm.tiles_missing > 3 and not bm.image.any()  # transparent, no exception
    assert len(handler.requests) == 3  # after 3 failures in a row it stops asking
    assert source.counters["failed"] == 3 and source.counters["skipped"] == bm.tiles_missing - 3
    assert not (tmp_path / "cache").exists() or not any(p.is_file() for p in (tmp_path / "cache").rglob("*"))


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=2048))
def test_decode_tile_never_raises(data: bytes) -> None:
    tile = decode_tile(data)
    assert tile is None or tile.shape == (256, 256, 4)


@settings(max_examples=100, deadline=None)
@given(st.integers(min_value=0, max_value=len(png_tile(1, 2))), st.integers(min_value=0, max_value=255))
def test_decode_tile_of_a_truncated_or_flipped_png(cut: int, flip: int) -> None:
    data = bytearray(png_tile(1, 2)[:cut])
    if data:
        data[flip % len(data)] ^= 0xFF
    tile = decode_tile(bytes(data))
    assert tile is None or tile.shape == (256, 256, 4)


def test_a_basemap_across_the_antimeridian_takes_tiles_from_both_edges_of_the_world(tmp_path: Path) -> None:
    z = 12
    n = 2**z
    path = tmp_path / "dateline.mbtiles"
    with sqlite3.connect(path) as db:
        db.execute("CREATE TABLE metadata (name TEXT, value TEXT)")
        db.execute("CREATE TABLE tiles (zoom_level INTEGER, tile_column INTEGER, tile_row INTEGER, tile_data BLOB)")
        _, cy = xyz_tile(-16.5, 179.99, z)
        for x in (0, 1, n - 2, n - 1):
            for y in range(cy - 2, cy + 3):
                db.execute("INSERT INTO tiles VALUES (?, ?, ?, ?)", (z, x, n - 1 - y, png_tile(x, y)))
    db.close()
    source = open_tiles(str(path))
    frame = LocalFrame(-16.5, 179.9995)
    bm = warp(frame, (-3000.0, 3000.0), (-2000.0, 2000.0), 600, z, source.tile)
    source.close()
    assert bm.tiles_missing == 0
    for lon in (179.98, -179.98):  # west and east of the antimeridian
        px, py = frame.to_local([-16.5], [lon])
        tx, ty = xyz_tile(-16.5, lon, z)
        assert tuple(_pixel_at(bm.image, bm.extent, float(px[0]), float(py[0]))[:3]) == colour_of(tx, ty)


def test_report_refuses_a_bad_tiles_flag_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from rssiloc.services.offline.report.__main__ import main

    flight = tmp_path / "flight.csv"
    flight.write_text("time_s,lat,lon,alt_m,channel,rssi_dbm\n")
    assert main([str(flight), "--tiles", "ftp://example.invalid/{z}/{x}/{y}.png"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "http(s) URL template or a .mbtiles file" in err[0]
    assert not (tmp_path / "report.html").exists()

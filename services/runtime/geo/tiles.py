"""Where basemap tiles come from: a slippy-map URL template (fetched, cached) or a local MBTiles file (read only);
`rssiloc report` draws them into its map, `rssiloc view` serves them to the browser map (`/tiles/{z}/{x}/{y}`).

Never required: a tile that cannot be had (no network, an HTTP error, a bad image, a missing row) is counted and
left out, and after FAIL_LIMIT failed fetches in a row the source stops asking (an offline machine waits seconds,
not minutes). Fetches say who they are (USER_AGENT, as tile servers' usage policies ask) and are cached on disk,
reused for CACHE_MAX_AGE_S (OpenStreetMap's policy asks for at least 7 days). An MBTiles file is opened read-only
(sqlite3, `mode=ro`: the file is never written) and its rows are TMS: row = 2^z - 1 - y.
"""

from __future__ import annotations

import hashlib
import http.client
import io
import logging
import os
import sqlite3
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np
import numpy.typing as npt
from PIL import Image

from rssiloc import __version__

log = logging.getLogger("rssiloc.tiles")

RGBA = npt.NDArray[np.uint8]
TILE_PX = 256  # the slippy-map tile's side, px
USER_AGENT = f"rssiloc/{__version__} (rssiloc basemap; Python urllib)"
TIMEOUT_S = 10.0
FAIL_LIMIT = 3
CACHE_MAX_AGE_S = 7 * 24 * 3600
MAX_TILE_BYTES = 4 * 1024 * 1024
OSM_ATTRIBUTION = "© OpenStreetMap contributors"


def decode_tile(data: bytes) -> RGBA | None:
    """PNG/JPEG/WebP bytes -> (TILE_PX, TILE_PX, 4) RGBA, resized if the tile is another size; None if not an image."""
    try:
        with Image.open(io.BytesIO(data)) as img:
            rgba = img.convert("RGBA")
            if rgba.size != (TILE_PX, TILE_PX):
                rgba = rgba.resize((TILE_PX, TILE_PX), Image.Resampling.BILINEAR)
            return np.asarray(rgba, dtype=np.uint8)
    except Exception:  # foreign bytes: PIL raises SyntaxError, EOFError, struct.error, ... on a broken image
        return None


class TileSource:
    """A tile source: tile(z, x, y) -> RGBA or None; min_zoom..max_zoom; attribution to print on the map."""

    min_zoom = 0
    max_zoom = 19
    attribution = ""

    def __init__(self) -> None:
        self.counters: dict[str, int] = {}

    def _count(self, what: str) -> None:
        self.counters[what] = self.counters.get(what, 0) + 1

    def raw(self, z: int, x: int, y: int) -> bytes | None:
        raise NotImplementedError

    def tile(self, z: int, x: int, y: int) -> RGBA | None:
        data = self.raw(z, x, y)
        if data is None:
            return None
        tile = decode_tile(data)
        if tile is None:
            self._count("bad_image")
        return tile

    def close(self) -> None:
        """Release what the source holds (a database connection)."""


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rssiloc" / "tiles"


class UrlTiles(TileSource):
    """Tiles from an http(s) template with {z}, {x} and {y}, e.g. https://tile.openstreetmap.org/{z}/{x}/{y}.png."""

    def __init__(self, template: str, cache_dir: Path, attribution: str | None = None,
                 retry_after_s: float | None = None) -> None:
        """`retry_after_s`: after FAIL_LIMIT failures, ask again this long after the last (None: never; a live
        view asks again, a one-shot report does not)."""
        super().__init__()
        check_template(template)
        self.template = template
        self.cache = cache_dir / hashlib.sha256(template.encode()).hexdigest()[:16]
        host = urllib.parse.urlsplit(template).hostname or ""
        self.attribution = attribution or (OSM_ATTRIBUTION if host.endswith("openstreetmap.org")
                                           else f"tiles: {host}")
        self._fails_in_a_row = 0
        self._failed_at = 0.0
        self.retry_after_s = retry_after_s

    def _path(self, z: int, x: int, y: int) -> Path:
        return self.cache / str(z) / str(x) / f"{y}.tile"

    def raw(self, z: int, x: int, y: int) -> bytes | None:
        path = self._path(z, x, y)
        try:
            if time.time() - path.stat().st_mtime < CACHE_MAX_AGE_S:
                self._count("cached")
                return path.read_bytes()
        except OSError:
            pass
        if self._fails_in_a_row >= FAIL_LIMIT and (
                self.retry_after_s is None or time.monotonic() - self._failed_at < self.retry_after_s):
            self._count("skipped")
            return None
        url = self.template.replace("{z}", str(z)).replace("{x}", str(x)).replace("{y}", str(y))
        request = urllib.request.Request(url, headers={"User-Agent": USER_AGENT})
        try:
            with urllib.request.urlopen(request, timeout=TIMEOUT_S) as resp:  # http(s) only: check_template
                data = resp.read(MAX_TILE_BYTES + 1)
            if len(data) > MAX_TILE_BYTES:
                raise ValueError(f"tile larger than {MAX_TILE_BYTES} bytes")
        except (urllib.error.URLError, http.client.HTTPException, OSError, ValueError) as exc:
            self._fails_in_a_row += 1
            self._failed_at = time.monotonic()
            self._count("failed")
            log.warning("basemap tile %s/%s/%s: %s (the map is drawn without it)", z, x, y, exc)
            return None
        self._fails_in_a_row = 0
        self._count("fetched")
        if decode_tile(data) is not None:  # cache only images, written whole (a temp file renamed into place)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_name(f".{path.name}.{os.getpid()}")
                tmp.write_bytes(data)
                os.replace(tmp, path)
            except OSError as exc:
                log.warning("tile cache %s: %s", path.parent, exc)
        return data


class MBTiles(TileSource):
    """Raster tiles from an MBTiles file (sqlite3; png, jpg or webp tiles; TMS rows)."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        try:
            # any thread may read (the view's HTTP threads, one at a time: its caller serialises)
            self.db = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True, check_same_thread=False)
            meta = dict(self.db.execute("SELECT name, value FROM metadata").fetchall())
            lo, hi = self.db.execute("SELECT MIN(zoom_level), MAX(zoom_level) FROM tiles").fetchone()
        except sqlite3.Error as exc:
            raise ValueError(f"{path}: not an MBTiles file ({exc})") from None
        if lo is None:
            raise ValueError(f"{path}: the MBTiles file has no tiles")
        fmt = str(meta.get("format", "png")).lower()
        if fmt in ("pbf", "mvt"):
            raise ValueError(f"{path}: vector tiles ({fmt}) are not drawn: give a raster MBTiles (png, jpg, webp)")
        self.min_zoom, self.max_zoom = int(lo), int(hi)
        self.attribution = str(meta.get("attribution") or f"tiles: {path.name}")

    def raw(self, z: int, x: int, y: int) -> bytes | None:
        try:
            row = self.db.execute("SELECT tile_data FROM tiles WHERE zoom_level=? AND tile_column=? AND tile_row=?",
                                  (z, x, 2**z - 1 - y)).fetchone()
        except sqlite3.Error as exc:
            self._count("failed")
            log.warning("basemap tile %s/%s/%s: %s", z, x, y, exc)
            return None
        if row is None:
            self._count("missing")
            return None
        self._count("read")
        return bytes(row[0])

    def close(self) -> None:
        self.db.close()


def check_template(template: str) -> None:
    """A usable template is http(s) with {z}, {x} and {y}; anything else is a ValueError naming what is wrong."""
    scheme = urllib.parse.urlsplit(template).scheme
    if scheme not in ("http", "https"):
        raise ValueError(f"--tiles {template!r}: an http(s) URL template or a .mbtiles file")
    missing = [p for p in ("{z}", "{x}", "{y}") if p not in template]
    if missing:
        raise ValueError(f"--tiles {template!r}: the template needs {', '.join(missing)}")


def open_tiles(spec: str, cache_dir: Path | None = None, attribution: str | None = None,
               retry_after_s: float | None = None) -> TileSource:
    """--tiles SPEC: a .mbtiles file, else a URL template (UrlTiles' `retry_after_s`). ValueError for one that
    cannot be used."""
    path = Path(spec)
    if spec.lower().endswith(".mbtiles") or (path.is_file() and "://" not in spec):
        if not path.is_file():
            raise ValueError(f"--tiles {spec}: no such file")
        source: TileSource = MBTiles(path)
        if attribution:
            source.attribution = attribution
        return source
    return UrlTiles(spec, cache_dir or default_cache_dir(), attribution, retry_after_s)


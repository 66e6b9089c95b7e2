"""A basemap under a map drawn in a local metric frame: slippy-map tiles (Web Mercator, XYZ) warped pixel by pixel.

The report's map is a transverse Mercator centred on the data, tiles are Web Mercator: every output pixel's centre is
taken back to WGS84, then to its tile and the pixel in it (nearest), so the basemap sits exactly under the track at
any latitude, and across the antimeridian (tile columns wrap). The zoom is the one whose ground resolution matches
the output's, lowered until at most MAX_TILES tiles are needed. Pure: tiles come from a callable.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rssiloc.services.runtime.geo.frame import LocalFrame
from rssiloc.services.runtime.geo.tiles import RGBA, TILE_PX

Array = npt.NDArray[np.float64]
MAX_TILES = 48  # tiles one map may need (a tile server's fair use; the zoom drops until it fits)
MAX_LAT = 85.0511287798066  # Web Mercator's edge
EQUATOR_M_PER_PX = 2 * math.pi * 6378137.0 / TILE_PX  # ground metres per pixel at zoom 0 on the equator


@dataclass(frozen=True)
class Basemap:
    """image (H, W, 4) RGBA over extent (x0, x1, y0, y1) metres in the map's frame (row 0 is the north edge)."""

    image: RGBA
    extent: tuple[float, float, float, float]
    zoom: int
    tiles_used: int
    tiles_missing: int


def mercator_px(lat: Array, lon: Array, zoom: int) -> tuple[Array, Array]:
    """Global Web Mercator pixel coordinates (x east, y south) at `zoom` of (N,) degrees; x wraps at the world."""
    world = TILE_PX * 2.0**zoom
    x = (lon + 180.0) / 360.0 * world
    phi = np.radians(np.clip(lat, -MAX_LAT, MAX_LAT))
    y = (1.0 - np.arcsinh(np.tan(phi)) / math.pi) / 2.0 * world
    return x % world, y


def tiles_for(lat: Array, lon: Array, zoom: int) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """(N,) tile column and row (XYZ, row 0 at the north) of each point."""
    x, y = mercator_px(lat, lon, zoom)
    n = 2**zoom
    return np.floor(x / TILE_PX).astype(np.int64) % n, np.clip(np.floor(y / TILE_PX).astype(np.int64), 0, n - 1)


def choose_zoom(frame: LocalFrame, xlim: tuple[float, float], ylim: tuple[float, float], width_px: int,
                min_zoom: int = 0, max_zoom: int = 19) -> int:
    """The zoom whose pixel is no coarser than the output's, within [min_zoom, max_zoom] and MAX_TILES."""
    lat, lon = frame.to_geodetic(np.linspace(*xlim, 9).repeat(9), np.tile(np.linspace(*ylim, 9), 9))
    m_per_px = (xlim[1] - xlim[0]) / width_px
    cos_lat = max(math.cos(math.radians(float(np.clip(np.abs(lat).max(), 0, MAX_LAT)))), 1e-6)
    zoom = math.ceil(math.log2(max(EQUATOR_M_PER_PX * cos_lat / m_per_px, 1.0)))
    zoom = min(max(zoom, min_zoom), max_zoom)
    while zoom > min_zoom:
        cols, rows = tiles_for(lat, lon, zoom)
        span_x = (int(cols.max()) - int(cols.min())) % 2**zoom + 1  # columns wrap at the antimeridian
        if span_x * (int(rows.max()) - int(rows.min()) + 1) <= MAX_TILES:
            break
        zoom -= 1
    return zoom


def warp(frame: LocalFrame, xlim: tuple[float, float], ylim: tuple[float, float], width_px: int, zoom: int,
         get_tile: Callable[[int, int, int], RGBA | None]) -> Basemap:
    """The basemap over xlim x ylim (metres in `frame`), width_px wide (height by the aspect), from tiles at `zoom`.
    get_tile(z, x, y) gives a (TILE_PX, TILE_PX, 4) RGBA tile or None (missing: left transparent)."""
    height_px = max(1, round(width_px * (ylim[1] - ylim[0]) / (xlim[1] - xlim[0])))
    dx, dy = (xlim[1] - xlim[0]) / width_px, (ylim[1] - ylim[0]) / height_px
    xs = xlim[0] + (np.arange(width_px) + 0.5) * dx
    ys = ylim[1] - (np.arange(height_px) + 0.5) * dy  # row 0 at the top (north)
    gx, gy = np.meshgrid(xs, ys)
    lat, lon = frame.to_geodetic(gx.ravel(), gy.ravel())
    px, py = mercator_px(lat, lon, zoom)
    n = 2**zoom
    col = np.floor(px / TILE_PX).astype(np.int64) % n
    row = np.clip(np.floor(py / TILE_PX).astype(np.int64), 0, n - 1)
    ix = np.clip((px % TILE_PX).astype(np.int64), 0, TILE_PX - 1)
    iy = np.clip((py % TILE_PX).astype(np.int64), 0, TILE_PX - 1)
    out = np.zeros((lat.size, 4), dtype=np.uint8)
    ident = col * n + row
    used = missing = 0
    for tid in np.unique(ident):
        c, r = int(tid // n), int(tid % n)
        tile = get_tile(zoom, c, r)
        if tile is None:
            missing += 1
            continue
        used += 1
        sel = ident == tid
        out[sel] = tile[iy[sel], ix[sel]]
    return Basemap(out.reshape(height_px, width_px, 4), (xlim[0], xlim[1], ylim[0], ylim[1]), zoom, used, missing)

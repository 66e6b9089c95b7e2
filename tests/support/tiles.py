"""Map tiles for the basemap tests: each XYZ tile a flat colour of its own, as PNG, in a tiny .mbtiles (TMS rows
flipped), so a test can tell which tile a point was drawn from."""

from __future__ import annotations

import io
import math
import sqlite3
from pathlib import Path

from PIL import Image


def xyz_tile(lat: float, lon: float, z: int) -> tuple[int, int]:
    """The slippy-map tile of a point (OpenStreetMap wiki's formula, written out independently of basemap.py)."""
    n = 2**z
    x = int((lon + 180.0) / 360.0 * n)
    lat_r = math.radians(lat)
    y = int((1.0 - math.log(math.tan(lat_r) + 1.0 / math.cos(lat_r)) / math.pi) / 2.0 * n)
    return x, y


def colour_of(x: int, y: int) -> tuple[int, int, int]:
    return (x * 37) % 256, (y * 91) % 256, 200


def png_tile(x: int, y: int) -> bytes:
    buf = io.BytesIO()
    Image.new("RGB", (256, 256), colour_of(x, y)).save(buf, format="PNG")
    return buf.getvalue()


def make_mbtiles(path: Path, lat: float, lon: float, z: int, radius: int = 3, fmt: str = "png") -> None:
    """An MBTiles file with (2 radius + 1)^2 solid tiles about the point's tile at zoom z, rows in TMS order."""
    cx, cy = xyz_tile(lat, lon, z)
    with sqlite3.connect(path) as db:
        db.execute("CREATE TABLE metadata (name TEXT, value TEXT)")
        db.execute("CREATE TABLE tiles (zoom_level INTEGER, tile_column INTEGER, tile_row INTEGER, tile_data BLOB)")
        db.executemany("INSERT INTO metadata VALUES (?, ?)", [("name", "test"), ("format", fmt),
                                                              ("attribution", "test tiles")])
        for x in range(cx - radius, cx + radius + 1):
            for y in range(cy - radius, cy + radius + 1):
                db.execute("INSERT INTO tiles VALUES (?, ?, ?, ?)", (z, x, 2**z - 1 - y, png_tile(x, y)))
    db.close()

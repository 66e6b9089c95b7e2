"""The view's flags: the argument parser and the checks of --host, the fence file and the basemap before any
session opens."""

from __future__ import annotations

import argparse
import ipaddress
import re
from pathlib import Path

from rssiloc.schemas import keys
from rssiloc.services.runtime.bus.arg_types import integer, positive
from rssiloc.services.runtime.bus.service import add_common_args
from rssiloc.services.runtime.foxglove.fence import fence_geojson
from rssiloc.services.runtime.geo.tiles import default_cache_dir, open_tiles

STATUS_VEHICLE = "all"
_LABEL = r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?"  # RFC 1123
HOST_NAME = re.compile(rf"(?=.{{1,253}}$){_LABEL}(\.{_LABEL})*")


def parser(description: str | None) -> argparse.ArgumentParser:
    """`rssiloc view`'s flags; `description` heads --help (the service's module docstring)."""
    parser = argparse.ArgumentParser(prog="rssiloc view", description=description,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--host", default="127.0.0.1",
                        help="address the WebSocket server and the map page bind (default 127.0.0.1; 0.0.0.0 exposes "
                             "them)")
    parser.add_argument("--port", type=integer(0, 65535), default=8765,
                        help="their port (default 8765, Foxglove's; 0 = any free port, logged)")
    parser.add_argument("--fence", type=Path, default=None, metavar="FILE",
                        help="a geofence (GeoJSON Polygon, Feature or FeatureCollection) to draw on /map/fence")
    parser.add_argument("--tiles", default=None, metavar="URL_TEMPLATE|FILE.mbtiles",
                        help="a basemap under the browser map: a slippy-map URL template with {z}, {x}, {y} (e.g. "
                             "https://tile.openstreetmap.org/{z}/{x}/{y}.png: fetched by the view, cached on disk) or "
                             "a raster .mbtiles file (offline); default none: nothing is fetched")
    parser.add_argument("--tile-cache", type=Path, default=None, metavar="DIR",
                        help=f"where fetched tiles are kept (default {default_cache_dir()})")
    parser.add_argument("--tiles-attribution", default=None, metavar="TEXT",
                        help="the basemap's attribution shown on the map (default: the tile server's or the file's)")
    parser.add_argument("--status-period-s", type=positive(3600.0), default=1.0,
                        help=f"publish counters on {keys.status(STATUS_VEHICLE, 'view')} this often (s)")
    add_common_args(parser)
    return parser


def check(args: argparse.Namespace) -> None:
    """Flags that cannot work: ValueError, one line, before any session opens."""
    host = args.host
    try:
        ipaddress.ip_address(host)
    except ValueError:
        if not HOST_NAME.fullmatch(host):
            raise ValueError(f"--host {host!r} is not an IP address or host name") from None
    args.fence_geojson = fence_geojson(args.fence) if args.fence is not None else None
    if args.tiles is not None:
        open_tiles(args.tiles, args.tile_cache, args.tiles_attribution).close()  # ValueError for one unusable

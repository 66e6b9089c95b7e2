"""The view's servers: foxglove-sdk's WebSocket server on a loopback port and the front door in front of it (the
Foxglove protocols, the browser map drawn from the map state, the basemap tiles), started and stopped together."""

from __future__ import annotations

import argparse
import ipaddress
from dataclasses import dataclass
from logging import Logger

import foxglove

from rssiloc import __version__
from rssiloc.services.runtime.geo.tiles import TileSource, open_tiles
from rssiloc.services.view.front import FrontDoor
from rssiloc.services.view.listener import Listener
from rssiloc.services.view.map_state import MapState

TILE_RETRY_S = 60.0  # a tile server that failed FAIL_LIMIT times in a row is asked again this much later
BACKEND_HOST = "127.0.0.1"  # foxglove-sdk's own server: loopback only, behind view.front


@dataclass(frozen=True)
class Servers:
    """The running servers and what they serve: foxglove-sdk's, the front door, the map state, the tiles (or None)."""

    server: foxglove.WebSocketServer
    front: FrontDoor
    state: MapState
    tiles: TileSource | None

    def stop(self, log: Logger) -> None:
        """Stop both servers; log the basemap's tile counters and close it."""
        self.front.stop()
        self.server.stop()
        if self.tiles is not None:
            log.info("basemap tiles: %s", ", ".join(f"{k} {v}" for k, v in sorted(self.tiles.counters.items()))
                     or "none")
            self.tiles.close()


def start(args: argparse.Namespace, listener: Listener, context: foxglove.Context, log: Logger) -> Servers | None:
    """Both servers up on --host:--port (the front door) and loopback (foxglove-sdk's), and logged where; None, with
    the error logged and whatever started stopped again, when one cannot start."""
    try:
        server = foxglove.start_server(name=f"rssiloc view {__version__}", host=BACKEND_HOST, port=0,
                                       server_listener=listener, context=context)
    except Exception as exc:  # foxglove's bind error has no stable type
        log.error("cannot start the Foxglove server on %s: %s", BACKEND_HOST, exc)
        return None
    try:
        tiles = None if args.tiles is None else open_tiles(args.tiles, args.tile_cache, args.tiles_attribution,
                                                           TILE_RETRY_S)
    except ValueError as exc:  # checked at start: the file went away since
        log.error("%s", exc)
        server.stop()
        return None
    basemap = None if tiles is None else {"url": "tiles/{z}/{x}/{y}", "attribution": tiles.attribution,
                                          "min_zoom": tiles.min_zoom, "max_zoom": tiles.max_zoom}
    state = MapState(args.fence_geojson, basemap)
    try:
        front = FrontDoor(args.host, args.port, server.port, state.snapshot_json, tiles)
    except OSError as exc:  # an address in use, a host that does not resolve or is not ours
        log.error("cannot serve on %s:%s: %s", args.host, args.port, exc)
        server.stop()
        if tiles is not None:
            tiles.close()
        return None
    front.start()
    _announce(args.host, front.port, server.port, log)
    return Servers(server, front, state, tiles)


def _announce(host: str, port: int, backend_port: int, log: Logger) -> None:
    """Log the addresses to open, and whether they are exposed beyond this host."""
    try:
        exposed = not ipaddress.ip_address(host).is_loopback
    except ValueError:
        exposed = host != "localhost"
    url_host = f"[{host}]" if ":" in host else host
    log.info("Foxglove WebSocket server on ws://%s:%d%s", url_host, port,
             " (exposed beyond this host)" if exposed else "")
    log.info("live map on http://%s:%d/", url_host, port)
    log.debug("foxglove-sdk's own server on ws://%s:%d (behind the front door)", BACKEND_HOST, backend_port)

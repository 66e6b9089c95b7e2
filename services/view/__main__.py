"""`rssiloc view`: a live Foxglove view of the bus: a Foxglove WebSocket server (foxglove-sdk) fed from Zenoh.

Consumes: every row of the key registry that carries a message (samples, positions, calibrations, estimates,
statuses, the simulator's truth, the autopilot state, plans, commands, acks), for every vehicle and channel, each
with its registry delivery (a view started mid-flight gets the publishers' caches: the latest estimate,
calibration, truth and plan, and the samples so far). Produces, on `--host:--port` (default 127.0.0.1:8765,
loopback only: `--host 0.0.0.0` exposes it):
- the Foxglove WebSocket protocol (subprotocol foxglove.sdk.v1, or foxglove.websocket.v1 for Lichtblick and
  @foxglove/ws-protocol clients: view.front relays to foxglove-sdk's server on a loopback port); every rssiloc
  message on a topic named by its key (JSON, with its JSON Schema), and the map topics derived from them
  (runtime.foxglove_topics: foxglove.LocationFix for positions and estimates, foxglove.GeoJSON for the track, each
  estimate's 95% region, the first loiter, the truth, the planner's waypoints and `--fence FILE`). Open it in
  Foxglove ("Open connection", Foxglove WebSocket, ws://127.0.0.1:8765) with the layout deploy/foxglove-layout.json;
- a live map for any browser at http://127.0.0.1:8765/ (view.map_page.html: the track, each estimate and its 95%
  region, the fence, the planner's plan and found channels; no tile server needed: `--tiles` for a basemap, served
  from here as /tiles/{z}/{x}/{y}), drawn from /state.json (view.map_state).
Status: `rssiloc/all/status/view` (received, sent, sent_map, rejected_<reason>, topics, clients).

Zenoh callbacks only enqueue (at most QUEUE_MAX samples: beyond, `dropped_overload`); one thread validates, derives
and hands the messages to the server, which queues them per client (foxglove-sdk drops the oldest for a client that
cannot keep up, never blocking the bus).
"""

from __future__ import annotations

import argparse
import contextlib
import ipaddress
import queue
import re
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import foxglove
import zenoh
from foxglove.websocket import Client, ServerListener

from rssiloc import __version__
from rssiloc.schemas import keys
from rssiloc.schemas.messages import ServiceStatus
from rssiloc.services.runtime.arg_types import integer, positive
from rssiloc.services.runtime.bus import Bus
from rssiloc.services.runtime.foxglove_fence import fence_geojson
from rssiloc.services.runtime.foxglove_map import MapTopics
from rssiloc.services.runtime.service import Ready, add_common_args, service_main
from rssiloc.services.runtime.tiles import default_cache_dir, open_tiles
from rssiloc.services.view.front import FrontDoor
from rssiloc.services.view.hub import ViewHub
from rssiloc.services.view.map_state import MapState

STATUS_VEHICLE = "all"
QUEUE_MAX = 100_000  # ~25 MB of samples: minutes of a 50-vehicle fleet if the view stalls
_LABEL = r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?"  # RFC 1123
HOST_NAME = re.compile(rf"(?=.{{1,253}}$){_LABEL}(\.{_LABEL})*")
TILE_RETRY_S = 60.0  # a tile server that failed FAIL_LIMIT times in a row is asked again this much later
BACKEND_HOST = "127.0.0.1"  # foxglove-sdk's own server: loopback only, behind view.front
FENCE_PERIOD_S = 5.0  # the fence again this often (wall clock): it changes never, viewers come and go


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rssiloc view", description=__doc__,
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


def message_rows() -> list[str]:
    """The key expressions the view subscribes to: every registry row with a message."""
    return [spec.pattern for spec in keys.REGISTRY if spec.message is not None]


class _Listener(ServerListener):
    """Counts clients; asks the worker to send a topic's latest message to a client that subscribes to it."""

    def __init__(self, inbox: queue.Queue[Any]) -> None:
        self.inbox = inbox
        self.clients: set[int] = set()
        self.subscriptions: dict[int, set[int]] = {}

    def on_subscribe(self, client: Client, channel: Any) -> None:
        self.clients.add(client.id)
        self.subscriptions.setdefault(client.id, set()).add(channel.id)
        with contextlib.suppress(queue.Full):  # a stalled view: the topic's next message will come anyway
            self.inbox.put_nowait(("relog", channel.topic))

    def on_unsubscribe(self, client: Client, channel: Any) -> None:
        subs = self.subscriptions.get(client.id)
        if subs is not None:
            subs.discard(channel.id)
            if not subs:
                self.subscriptions.pop(client.id, None)
                self.clients.discard(client.id)


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    log = bus.counters.log
    inbox: queue.Queue[Any] = queue.Queue(maxsize=QUEUE_MAX)
    listener = _Listener(inbox)
    context = foxglove.Context()
    try:
        server = foxglove.start_server(name=f"rssiloc view {__version__}", host=BACKEND_HOST, port=0,
                                       server_listener=listener, context=context)
    except Exception as exc:  # foxglove's bind error has no stable type
        log.error("cannot start the Foxglove server on %s: %s", BACKEND_HOST, exc)
        return 1
    try:
        tiles = None if args.tiles is None else open_tiles(args.tiles, args.tile_cache, args.tiles_attribution,
                                                           TILE_RETRY_S)
    except ValueError as exc:  # checked at start: the file went away since
        log.error("%s", exc)
        server.stop()
        return 1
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
        return 1
    front.start()
    try:
        exposed = not ipaddress.ip_address(args.host).is_loopback
    except ValueError:
        exposed = args.host != "localhost"
    url_host = f"[{args.host}]" if ":" in args.host else args.host
    log.info("Foxglove WebSocket server on ws://%s:%d%s", url_host, front.port,
             " (exposed beyond this host)" if exposed else "")
    log.info("live map on http://%s:%d/", url_host, front.port)
    log.debug("foxglove-sdk's own server on ws://%s:%d (behind the front door)", BACKEND_HOST, server.port)
    maps = MapTopics(args.fence_geojson)
    hub = ViewHub(context, bus.counters, maps, state)
    instance = args.instance or "view"

    def on_sample(sample: zenoh.Sample) -> None:
        try:
            inbox.put_nowait((str(sample.key_expr), str(sample.encoding), sample.payload.to_bytes()))
        except queue.Full:
            bus.counters.add("dropped_overload")

    for row in message_rows():
        bus.subscribe_raw(row, on_sample)
    ready()
    last_status = last_fence = 0.0
    try:
        while not stop.is_set():
            try:
                item = inbox.get(timeout=0.1)
            except queue.Empty:
                item = None
            if item is not None:
                try:
                    if item[0] == "relog":
                        hub.relog(item[1])
                    else:
                        hub.handle(*item)
                except Exception as exc:  # never seen: one message lost, not the view
                    bus.counters.reject("view_failed", f"{item[0]!r}: {type(exc).__name__}: {exc}")
            now = time.monotonic()
            if maps.fence is not None and now - last_fence >= FENCE_PERIOD_S:
                fence = maps.fence_message(time.time_ns())
                if fence is not None:
                    hub.send_map(fence, time.time_ns())
                last_fence = now
            if now - last_status >= args.status_period_s:
                counters = {**bus.counters.snapshot(), "topics": hub.topics, "clients": len(listener.clients)}
                bus.publish(keys.status(STATUS_VEHICLE, "view"),
                            ServiceStatus(0, STATUS_VEHICLE, "view", instance, counters, __version__))
                last_status = now
    finally:
        front.stop()
        server.stop()
        if tiles is not None:
            log.info("basemap tiles: %s", ", ".join(f"{k} {v}" for k, v in sorted(tiles.counters.items())) or "none")
            tiles.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("view", build_parser(), run, argv, check)


if __name__ == "__main__":
    sys.exit(main())

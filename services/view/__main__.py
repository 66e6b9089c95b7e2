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
import queue
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

import foxglove
import zenoh

from rssiloc import __version__
from rssiloc.schemas import keys
from rssiloc.schemas.messages import ServiceStatus
from rssiloc.services.runtime.bus.service import Ready, service_main
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.foxglove.map import MapTopics
from rssiloc.services.view import options, servers
from rssiloc.services.view.hub import ViewHub
from rssiloc.services.view.listener import Listener
from rssiloc.services.view.options import STATUS_VEHICLE, check

QUEUE_MAX = 100_000  # ~25 MB of samples: minutes of a 50-vehicle fleet if the view stalls
FENCE_PERIOD_S = 5.0  # the fence again this often (wall clock): it changes never, viewers come and go


def build_parser() -> argparse.ArgumentParser:
    """The flags (options.py), with this module's docstring as --help's description."""
    return options.parser(__doc__)


def message_rows() -> list[str]:
    """The key expressions the view subscribes to: every registry row with a message."""
    return [spec.pattern for spec in keys.REGISTRY if spec.message is not None]


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    log = bus.counters.log
    inbox: queue.Queue[Any] = queue.Queue(maxsize=QUEUE_MAX)
    listener = Listener(inbox)
    context = foxglove.Context()
    up = servers.start(args, listener, context, log)
    if up is None:
        return 1
    maps = MapTopics(args.fence_geojson)
    hub = ViewHub(context, bus.counters, maps, up.state)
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
                handle(bus, hub, item)
            now = time.monotonic()
            if maps.fence is not None and now - last_fence >= FENCE_PERIOD_S:
                send_fence(hub, maps)
                last_fence = now
            if now - last_status >= args.status_period_s:
                publish_status(bus, hub, listener, instance)
                last_status = now
    finally:
        up.stop(log)
    return 0


def handle(bus: Bus, hub: ViewHub, item: tuple[Any, ...]) -> None:
    """One queued item to the hub: a client's request for a topic's latest message, or a message from the bus."""
    try:
        if item[0] == "relog":
            hub.relog(item[1])
        else:
            hub.handle(*item)
    except Exception as exc:  # never seen: one message lost, not the view
        bus.counters.reject("view_failed", f"{item[0]!r}: {type(exc).__name__}: {exc}")


def send_fence(hub: ViewHub, maps: MapTopics) -> None:
    fence = maps.fence_message(time.time_ns())
    if fence is not None:
        hub.send_map(fence, time.time_ns())


def publish_status(bus: Bus, hub: ViewHub, listener: Listener, instance: str) -> None:
    counters = {**bus.counters.snapshot(), "topics": hub.topics, "clients": len(listener.clients)}
    bus.publish(keys.status(STATUS_VEHICLE, "view"),
                ServiceStatus(0, STATUS_VEHICLE, "view", instance, counters, __version__))


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("view", build_parser(), run, argv, check)


if __name__ == "__main__":
    sys.exit(main())

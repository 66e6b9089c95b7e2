"""`rssiloc recorder`: record Zenoh keys into MCAP.

Consumes: `--keys` (default `rssiloc/**`, which covers every key of the registry). The keys of `--recover`
(default: samples, calibrations and the simulator's truth) come through AdvancedSubscribers: what their publishers
still cache when the recorder starts (a recorder started mid-flight records the flight so far) and what a link
outage made it miss are recovered, so the recording of the samples has no gap. Everything else (positions at map
rate, estimates, status) is recorded as it arrives: recovering it too would double the traffic that must cross a
57600 bit/s radio after an outage, within the 10 s a recovery query is given. `--live-only`: recover nothing.
Produces: FILE.mcap (and `rssiloc/all/status/recorder` counters). Next to the rssiloc messages it writes the map
topics derived from them (runtime.foxglove_map: foxglove.LocationFix and foxglove.GeoJSON under /map/..., what
Foxglove's Map panel draws; `--fence FILE` adds the geofence; `--no-map-topics` leaves them out).
Zenoh callbacks only enqueue; one thread writes, so the file is never
touched concurrently. The open chunk is flushed at least once per second (`--flush-s`), so a crash loses at most
about a second; SIGINT/SIGTERM finish the file (summary and index written). A write error stops the recorder with
exit code 1 and a clear message, never silently. A message that cannot be recorded (a key or encoding MCAP cannot
hold, a payload over 16 MiB) is a counted rejection (`rejected_<reason>`), written not at all, and recording goes on.
An existing file is never opened for writing: if FILE.mcap exists the recording goes to the first free
FILE-1.mcap, FILE-2.mcap, ... (logged); split files FILE-NNNN.mcap likewise. Flags are checked before any session
opens or file is created (exit 2, one line).
"""

from __future__ import annotations

import argparse
import queue
import sys
import threading
import time
from collections.abc import Sequence
from logging import Logger

from rssiloc import __version__
from rssiloc.schemas import keys
from rssiloc.schemas.messages import ServiceStatus
from rssiloc.services.recorder import options
from rssiloc.services.recorder.intake import Item, subscribe
from rssiloc.services.recorder.mcap_sink import McapSink
from rssiloc.services.recorder.options import RECOVERED_KEYS, STATUS_VEHICLE, check
from rssiloc.services.recorder.writer import Writer
from rssiloc.services.runtime.bus.service import Ready, service_main
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.foxglove.map import MapTopics

STOP_DRAIN_S = 5.0  # after SIGINT/SIGTERM: at most this long writing what still arrives, then the file is finished


def build_parser() -> argparse.ArgumentParser:
    """The flags (options.py), with this module's docstring as --help's description."""
    return options.parser(__doc__)


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    log = bus.counters.log
    try:
        sink = McapSink(args.out, split_bytes=int(args.split_mb * 1e6))
    except OSError as exc:
        log.error("cannot open %s: %s", args.out, exc)
        return 2
    inbox: queue.SimpleQueue[Item] = queue.SimpleQueue()
    writer = Writer(sink, None if args.no_map_topics else MapTopics(args.fence_geojson), bus.counters)
    instance = args.instance or "recorder"
    subscribe(bus, args.keys, [] if args.live_only else (args.recover or RECOVERED_KEYS), inbox)
    ready()
    code = 0
    try:
        record(bus, args, stop, inbox, writer, instance)
    except OSError as exc:
        log.error("write error, recording stopped: %s", exc)
        code = 1
    finally:
        if not finish(bus, sink, log, instance):
            code = 1
    return code


def record(bus: Bus, args: argparse.Namespace, stop: threading.Event, inbox: queue.SimpleQueue[Item],
           writer: Writer, instance: str) -> None:
    """Write what arrives until the stop signal and a drain of at most STOP_DRAIN_S, flushing every --flush-s and
    publishing the status every --status-period-s; an OSError (the file) ends it."""
    last_flush = last_status = time.monotonic()
    drain_until: float | None = None  # set at the stop signal
    while True:
        try:
            item = inbox.get(timeout=0.1)
        except queue.Empty:
            item = None
        if item is not None:
            writer.write(item)
        now = time.monotonic()
        if stop.is_set():
            # finish the file before any more network work: what is queued is written, but a bus that never
            # goes quiet must not keep the recorder from stopping
            drain_until = now + STOP_DRAIN_S if drain_until is None else drain_until
            if item is None or now >= drain_until:
                break
            continue
        if now - last_flush >= args.flush_s:
            writer.sink.flush()
            last_flush = now
        if now - last_status >= args.status_period_s:
            publish_status(bus, instance)
            last_status = now


def finish(bus: Bus, sink: McapSink, log: Logger, instance: str) -> bool:
    """Close the file (summary and index), log what it holds and publish the last status; False when the file could
    not be finished."""
    ok = True
    try:
        sink.close()
    except OSError as exc:
        log.error("could not finish %s: %s", sink.paths[-1], exc)
        ok = False
    log.info("recorded %d messages into %s", sink.messages, ", ".join(map(str, sink.paths)))
    try:
        publish_status(bus, instance)
    except Exception:  # the session may already be going down; the log line above has the figures
        log.debug("final status not published", exc_info=True)
    return ok


def publish_status(bus: Bus, instance: str) -> None:
    status = ServiceStatus(0, STATUS_VEHICLE, "recorder", instance, bus.counters.snapshot(), __version__)
    bus.publish(keys.status(STATUS_VEHICLE, "recorder"), status)


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("recorder", build_parser(), run, argv, check)


if __name__ == "__main__":
    sys.exit(main())

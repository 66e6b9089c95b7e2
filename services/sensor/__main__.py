"""rssiloc sensor: a real receiver on the companion computer -> one RSSI_SCAN per window on MAVLink, and/or
RssiSample on Zenoh.

Entry: `main(argv)`; `run(bus, args, stop, ready)`. Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import argparse
import logging
import select
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from rssiloc.services.runtime.bus.service import Ready, add_common_args, service_main
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.mavlink.clock import SourceClock
from rssiloc.services.runtime.mavlink.companion_link import MavlinkSide
from rssiloc.services.runtime.mavlink.fix_track import FixTrack
from rssiloc.services.sensor import options
from rssiloc.services.sensor.csv_log import CsvLog
from rssiloc.services.sensor.pipeline import SERVICE, Sensor

log = logging.getLogger("rssiloc.sensor")
POLL_S = 0.05  # longest wait for input before windows, heartbeat and status are looked at


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rssiloc sensor", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    options.add_source_args(p)
    options.add_window_args(p)
    options.add_output_args(p)
    add_common_args(p)
    return p


def wait_for_input(sensor: Sensor, stop: threading.Event) -> None:
    fds = [fd for fd in (sensor.source.fileno(), sensor.side.fileno()) if fd is not None]
    if not sensor.source.live:
        return  # a file: read on at once
    if fds:
        try:
            select.select(fds, [], [], POLL_S)
        except (OSError, ValueError):  # a descriptor closed under us (a port that went away): poll will see it
            stop.wait(POLL_S)
    else:
        stop.wait(POLL_S)


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    clock, track = SourceClock(), FixTrack()
    try:
        source = options.make_source(args, bus)
    except (OSError, ValueError) as exc:
        log.error("cannot open the source: %s", exc)
        return 2
    try:
        side = MavlinkSide(options.side_config(args), bus.counters, clock, track)
    except Exception as exc:  # pymavlink raises many kinds for a bad or busy connection
        source.close()
        log.error("cannot open --mavlink %s: %s", args.mavlink, exc)
        return 2
    try:
        csv_log = CsvLog(Path(args.csv_log), bus.counters) if args.csv_log else None
    except OSError as exc:  # created since the flags were checked, or not writable
        source.close()
        side.close()
        log.error("cannot open --csv-log %s: %s", args.csv_log, exc)
        return 2
    unit = options.unit_of(args)
    bus.counters.add("unit_dbfs" if unit == "dBFS" else "unit_dbm")  # the status says what the numbers are
    log.info("reading %s (%s), windows of %g s (%s) -> %s%s", args.serial or args.rtl_power or args.iq or args.sdr,
             unit, args.window_s, args.reduce, "Zenoh" if args.zenoh_publish else "RSSI_SCAN",
             f" and RSSI_SCAN on {args.mavlink_out}" if args.zenoh_publish and args.mavlink_out else "")
    sensor = Sensor(bus, args, source, side, clock, track, csv_log)
    ready()
    next_status = time.monotonic() + args.status_period_s
    try:
        while not stop.is_set():
            wait_for_input(sensor, stop)
            try:
                more = sensor.step()
            except Exception as exc:  # nothing a source reads stops the service: counted, logged, on
                bus.counters.reject("internal_error", f"{type(exc).__name__}: {exc}")
                stop.wait(POLL_S)
                continue
            if not more:
                log.info("end of input")
                break
            if time.monotonic() >= next_status:
                next_status = time.monotonic() + args.status_period_s
                sensor.status()
    finally:
        sensor.finish()
        source.close()
        side.close()
        if csv_log is not None:
            csv_log.close()
        log.info("counters at exit: %s", dict(sorted(bus.counters.snapshot().items())))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(SERVICE, build_parser(), run, argv, options.check)


if __name__ == "__main__":
    raise SystemExit(main())

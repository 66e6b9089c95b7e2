"""`rssiloc replay FILE.mcap`: republish a recording on its original keys, with the original payloads and t_ns.

Consumes: an MCAP written by `rssiloc recorder`. Produces: every recorded key (or those matching `--keys`).
Messages go out in the order the recorder received them (log_time), paced by the recorded gaps: `--speed X` is X
times the recorded pace, `--max` publishes as fast as the bus takes them (congestion control BLOCK, so nothing is
dropped). The payloads, and therefore every t_ns, are the recorded ones and the per-key order is the live order, so
an estimator fed by a replay computes what it computed live. A recording also holds the live estimates: replay only
the inputs (`--keys 'rssiloc/*/rssi/**'`, plus calibration) when a fresh estimator should publish its own.
Calibration and estimate keys are republished through AdvancedPublishers with a cache of 1, as live.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from schemas import keys
from services.runtime.bus import Bus
from services.runtime.recording import read_recording
from services.runtime.service import Ready, add_common_args, service_main

CACHED_KINDS = frozenset({"calibration", "estimate"})  # what live publishers keep for late joiners


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rssiloc replay", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("file", type=Path, metavar="FILE.mcap")
    pace = parser.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=float, default=1.0, help="times real time (default 1)")
    pace.add_argument("--max", action="store_true", help="as fast as possible")
    parser.add_argument("--keys", action="append", default=[], metavar="KEYEXPR",
                        help="replay only keys intersecting this key expression (repeatable)")
    add_common_args(parser)
    return parser


def cache_for(key: str) -> int | None:
    try:
        spec, _ = keys.parse(key)
    except ValueError:
        return None
    return 1 if spec.name in CACHED_KINDS else None


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    log = bus.counters.log
    if not args.file.is_file():
        log.error("no such recording: %s", args.file)
        return 2
    if args.speed <= 0:
        log.error("--speed must be > 0")
        return 2
    ready()
    start_wall = time.monotonic()
    first_t: int | None = None
    sent = 0
    try:
        for rec in read_recording(args.file, args.keys):
            if stop.is_set():
                break
            if not args.max:
                first_t = rec.log_time if first_t is None else first_t
                delay = (rec.log_time - first_t) / 1e9 / args.speed - (time.monotonic() - start_wall)
                if delay > 0 and stop.wait(delay):
                    break
            if rec.schema is not None:
                bus.publish_raw(rec.key, rec.schema, rec.payload, cache_for(rec.key))
            else:
                bus.session.put(rec.key, rec.payload, encoding=rec.encoding or None)
            sent += 1
    except Exception as exc:  # a truncated or corrupt file: say so, keep what was sent
        log.error("replay stopped after %d messages: %s (try `rssiloc recover`)", sent, exc)
        return 1
    log.info("replayed %d messages from %s in %.2f s", sent, args.file, time.monotonic() - start_wall)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("replay", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())

"""`rssiloc replay FILE.mcap`: republish a recording on its original keys, with the original payloads and t_ns.

Consumes: an MCAP written by `rssiloc recorder`. Produces: every recorded key (or those matching `--keys`).
Messages go out in the order the recorder received them (log_time), paced by the recorded gaps: `--speed X` is X
times the recorded pace, `--max` publishes as fast as the bus takes them (congestion control BLOCK, so nothing is
dropped). Before a key's first message, replay waits (`--wait-s`, 5 s in all) for a subscriber to match it: a
put made before the router has told this session of a subscriber reaches nobody. The payloads, and therefore
every t_ns, are the recorded ones and the per-key order is the live order, so an estimator fed by a replay computes
what it computed live. A recording also holds the live estimates: replay only
the inputs (`--keys 'rssiloc/*/rssi/**'`, plus calibration) when a fresh estimator should publish its own.
Every key is republished with its registry delivery (keys.REGISTRY: cache depth, answers to `get`), as live.
The Foxglove map topics of a recording (/map/...: not Zenoh keys) are not published: `rssiloc view` and a recorder
of the replay derive them again from the republished messages, exactly as they were derived live.
A file that is not an MCAP (or empty, or missing) is refused before any session opens (exit 2, one line); a damaged
one (a corrupted chunk, a crashed recorder's file without footer) has its intact messages replayed, then one line
naming `rssiloc recover` and exit 1.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import zenoh

from rssiloc.services.runtime.bus.service import Ready, add_common_args, service_main
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.foxglove.topics import is_map_topic
from rssiloc.services.runtime.recording import MAGIC, NOT_MCAP_HINT, RecordingError, read_recording


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rssiloc replay", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("file", type=Path, metavar="FILE.mcap")
    pace = parser.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=float, default=1.0, help="times real time (default 1)")
    pace.add_argument("--max", action="store_true", help="as fast as possible")
    parser.add_argument("--wait-s", type=float, default=5.0, metavar="S",
                        help="before a key's first message, wait for a subscriber to match it; S seconds in all "
                             "for the whole replay, then publish regardless (default 5; 0 = never wait)")
    parser.add_argument("--keys", action="append", default=[], metavar="KEYEXPR",
                        help="replay only keys intersecting this key expression (repeatable)")
    add_common_args(parser)
    return parser


def check(args: argparse.Namespace) -> None:
    """Flags and file that cannot work: ValueError, one line, before any session opens."""
    if not math.isfinite(args.speed) or args.speed <= 0:
        raise ValueError(f"--speed {args.speed}: must be a finite number > 0")
    if not math.isfinite(args.wait_s) or args.wait_s < 0:
        raise ValueError(f"--wait-s {args.wait_s}: must be a finite number >= 0")
    for expr in args.keys:
        try:
            keys_ok = bool(expr) and zenoh.KeyExpr(expr) is not None
        except Exception:  # zenoh.ZError
            keys_ok = False
        if not keys_ok:
            raise ValueError(f"--keys {expr!r} is not a valid key expression")
    if not args.file.is_file():
        raise ValueError(f"no such recording: {args.file}")
    try:
        with open(args.file, "rb") as f:
            head = f.read(len(MAGIC))
    except OSError as exc:
        raise ValueError(f"{args.file}: cannot open: {exc.strerror}") from None
    if head != MAGIC:
        what = "empty file (zero bytes)" if not head else "no MCAP magic at the start"
        raise ValueError(f"{args.file}: not an MCAP recording ({what}); {NOT_MCAP_HINT}")


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    log = bus.counters.log
    ready()
    start_wall = time.monotonic()
    first_t: int | None = None
    sent = 0
    wait_left = args.wait_s  # one budget: keys nobody subscribes to cost it once, not once each
    seen: set[str] = set()
    try:
        for rec in read_recording(args.file, args.keys):
            if stop.is_set():
                break
            if is_map_topic(rec.key):
                continue
            if not args.max:
                first_t = rec.log_time if first_t is None else first_t
                delay = (rec.log_time - first_t) / 1e9 / args.speed - (time.monotonic() - start_wall)
                if delay > 0 and stop.wait(delay):
                    break
            if rec.key not in seen:
                seen.add(rec.key)
                if wait_left > 0:
                    began = time.monotonic()
                    if not bus.wait_for_subscriber(rec.key, wait_left, stop):
                        log.info("no subscriber matched %s; replaying it regardless", rec.key)
                    wait_left -= time.monotonic() - began
                    if stop.is_set():
                        break
            if rec.schema is not None:
                bus.publish_raw(rec.key, rec.schema, rec.payload)
            else:
                bus.session.put(rec.key, rec.payload, encoding=rec.encoding or None)
            sent += 1
    except RecordingError as exc:  # a truncated or corrupt file: what was intact was sent; say so
        log.error("replayed %d messages; %s", sent, exc)
        return 1
    log.info("replayed %d messages from %s in %.2f s", sent, args.file, time.monotonic() - start_wall)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("replay", build_parser(), run, argv, check)


if __name__ == "__main__":
    sys.exit(main())

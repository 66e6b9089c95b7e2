"""`rssiloc status`: which rssiloc services are alive on the bus, and their newest counters.

Subscribes  rssiloc/alive/**  (liveliness: who is up now) and  rssiloc/*/status/*  ServiceStatus (with history: each
service's cached newest status arrives at once, then the live ones). It waits until every live service has reported
or --wait-s has passed, prints a table (or --json), and exits 0 when some service is alive, 1 when none is (a script
can tell an empty bus from a running system), 2 for bad flags.
"""

from __future__ import annotations

import argparse
import json
import logging
import threading
import time
from collections.abc import Sequence

from rssiloc.schemas import keys
from rssiloc.schemas.messages import ServiceStatus
from rssiloc.services.runtime.bus.service import Ready, add_common_args, default_instance, service_main
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.status.table import as_json, format_table, rows

log = logging.getLogger("rssiloc.status")
NAME = "status"
POLL_S = 0.05  # how often the wait checks whether every live service has reported
SILENT = frozenset({"router"})  # services that hold a token but publish no ServiceStatus: not waited for


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rssiloc status", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--wait-s", type=float, default=3.0, metavar="S",
                   help="the longest wait for the live services' statuses, s (default 3; the estimator reports "
                        "every 5 s, but its cached status arrives at once)")
    p.add_argument("--vehicle", default=None, help="only this vehicle's statuses")
    p.add_argument("--json", action="store_true", help='print {"services": [...]} as JSON')
    add_common_args(p)
    return p


def check(args: argparse.Namespace) -> None:
    if not 0.0 <= args.wait_s <= 3600.0:
        raise ValueError(f"--wait-s must be 0..3600 s, not {args.wait_s}")
    if args.vehicle is not None:
        keys.status(args.vehicle, NAME)  # ValueError naming a vehicle id that is no key chunk


def _alive(bus: Bus, timeout_s: float) -> set[tuple[str, str]]:
    """(service, instance) of every liveliness token up now."""
    out = set()
    for reply in bus.session.liveliness().get(keys.alive_all(), timeout=max(timeout_s, 0.1)):
        if reply.ok is None:
            continue
        parts = str(reply.ok.key_expr).split("/")
        if len(parts) == 4:  # rssiloc / alive / service / instance
            out.add((parts[2], parts[3]))
    return out


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    heard: list[ServiceStatus] = []
    lock = threading.Lock()

    def on_status(_key: str, msg: ServiceStatus) -> None:
        with lock:
            heard.append(msg)

    bus.subscribe(keys.status_all(args.vehicle or "*"), ServiceStatus, on_status)  # the row's history: cached ones
    ready()
    me = (NAME, args.instance or default_instance())  # service_main's own token: not listed
    alive = _alive(bus, args.wait_s) - {me}
    # the wait is this command's own, on this machine's clock: there is no source time to wait on before anything
    # is heard, and what it waits for (a reply) either comes or does not
    deadline = time.monotonic() + args.wait_s
    while not stop.is_set() and time.monotonic() < deadline:
        with lock:
            reported = {(s.service, s.instance) for s in heard}
        if {a for a in alive if a[0] not in SILENT} <= reported:
            break
        stop.wait(POLL_S)
    with lock:
        table = rows(alive, [s for s in heard if (s.service, s.instance) != me], args.vehicle)
    if args.json:
        print(json.dumps(as_json(table)))
    else:
        print(format_table(table) if table else "no rssiloc service heard")
    return 0 if alive else 1


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(NAME, build_parser(), run, argv, check)


if __name__ == "__main__":
    raise SystemExit(main())

"""The recorder's flags: the argument parser and the checks of every flag before any session opens or file is
created (the keys, the numbers, whether --out can be written, the fence file)."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

import zenoh

from rssiloc.schemas import keys
from rssiloc.services.recorder.mcap_sink import is_stream
from rssiloc.services.runtime.bus.service import add_common_args
from rssiloc.services.runtime.foxglove.fence import fence_geojson

STATUS_VEHICLE = "all"
RECOVERED_KEYS = keys.RECOVERED  # the registry's recovered rows: samples, calibrations, the simulator's truth


def parser(description: str | None) -> argparse.ArgumentParser:
    """`rssiloc recorder`'s flags; `description` heads --help (the service's module docstring)."""
    parser = argparse.ArgumentParser(prog="rssiloc recorder", description=description,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, metavar="FILE.mcap", help="the MCAP file to write")
    parser.add_argument("--keys", default=keys.ALL, help=f"key expression to record (default: {keys.ALL})")
    parser.add_argument("--split-mb", type=float, default=0.0,
                        help="start a new file FILE-NNNN.mcap after this many MB (default: 0 = one file)")
    parser.add_argument("--recover", action="append", default=None, metavar="KEYEXPR",
                        help="keys whose history and gaps are recovered from their publishers' caches (repeatable; "
                             f"default: {', '.join(RECOVERED_KEYS)})")
    parser.add_argument("--live-only", action="store_true",
                        help="record only what arrives live: no history from publishers' caches, no gap recovery")
    parser.add_argument("--flush-s", type=float, default=1.0, help="flush the open chunk at least this often (s)")
    parser.add_argument("--status-period-s", type=float, default=1.0,
                        help=f"publish counters on {keys.status(STATUS_VEHICLE, 'recorder')} this often (s)")
    parser.add_argument("--fence", type=Path, default=None, metavar="FILE",
                        help="a geofence (GeoJSON Polygon, Feature or FeatureCollection) to draw on /map/fence")
    parser.add_argument("--no-map-topics", action="store_true",
                        help="record only the rssiloc messages, not the Foxglove map topics derived from them")
    add_common_args(parser)
    return parser


def check_writable(path: Path) -> str | None:
    """A clear reason why `path` cannot be recorded to, or None; creates and touches nothing."""
    if path.is_dir():
        return f"--out {path} is a directory"
    if path.exists() and not path.is_file() and not is_stream(path):
        return f"--out {path} is not a regular file"
    parent = path.parent
    while not parent.exists():  # the nearest existing ancestor: the recorder creates the rest at start
        parent = parent.parent
    if not parent.is_dir():
        return f"cannot create {path.parent}: {parent} is not a directory"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"cannot write in {parent}: permission denied"
    return None


def key_expr(flag: str, text: str) -> zenoh.KeyExpr:
    try:
        if not text:
            raise ValueError("empty")
        return zenoh.KeyExpr(text)
    except Exception as exc:  # zenoh.ZError has no stable base; any refusal is a bad flag
        why = (str(exc).splitlines() or [type(exc).__name__])[0].split(" at /")[0]
        raise ValueError(f"{flag} {text!r} is not a valid key expression ({why})") from None


def check(args: argparse.Namespace) -> None:
    """Flags that cannot work: ValueError, one line (service_main exits 2 before any session or file)."""
    key_expr("--keys", args.keys)
    for expr in args.recover or ():
        key_expr("--recover", expr)
    for flag, value, low_ok in (("--split-mb", args.split_mb, True), ("--flush-s", args.flush_s, False),
                                ("--status-period-s", args.status_period_s, False)):
        if not math.isfinite(value) or value < 0 or (value == 0 and not low_ok):
            raise ValueError(f"{flag} {value}: must be a finite number {'>= 0' if low_ok else '> 0'}")
    problem = check_writable(args.out)
    if problem:
        raise ValueError(problem)
    args.fence_geojson = fence_geojson(args.fence) if args.fence is not None else None

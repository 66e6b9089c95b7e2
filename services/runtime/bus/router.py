"""`rssiloc router`: a Zenoh router in a Python session (what the GCS runs; services behind it are clients).

Listens on tcp/127.0.0.1:7447 only, with multicast scouting off, unless --listen, --multicast-scouting or a
--config file says otherwise (another host reaches it only through an interface named explicitly).
Declares `rssiloc/alive/router/{instance}` once it listens.
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Sequence

from rssiloc.services.runtime.bus.service import Ready, add_common_args, service_main
from rssiloc.services.runtime.bus.zenoh_bus import Bus


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rssiloc router", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_common_args(parser)
    # a router unless --mode or the --config file says otherwise; listens on tcp/127.0.0.1:7447 by default
    parser.set_defaults(default_mode="router")
    return parser


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    ready()
    stop.wait()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("router", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())

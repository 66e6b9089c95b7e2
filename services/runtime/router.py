"""`rssiloc router`: a Zenoh router in a Python session (what the GCS runs; services behind it are clients).

Declares `rssiloc/alive/router/{instance}` once it listens.
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Sequence

from services.runtime.bus import Bus
from services.runtime.service import Ready, add_common_args, service_main


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rssiloc router", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_common_args(parser)
    parser.set_defaults(mode="router")
    return parser


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    ready()
    stop.wait()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("router", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())

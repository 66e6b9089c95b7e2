"""`rssiloc <command> ...`: one console command dispatching to each service's `main(argv)`.

`python -m rssiloc <command>` is the same, and so is `python -m rssiloc.services.<package>` (see COMMANDS).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

from rssiloc import __version__

# command -> (module with main(argv), one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("rssiloc.services.simulator.__main__", "fly a simulated UAV, send its MAVLink (and CSV/tlog/truth)"),
    "ingest": ("rssiloc.services.ingest.__main__", "MAVLink from the aircraft -> RSSI samples and positions on Zenoh"),
    "sensor": ("rssiloc.services.sensor.__main__", "a real receiver (serial, rtl_power, IQ, SDR) -> RSSI_SCAN"),
    "estimator": ("rssiloc.services.estimator.__main__", "live estimator: samples + calibration -> estimates on Zenoh"),
    "calibrate": ("rssiloc.services.estimator.calibrate", "publish a calibration (P0, d0, n) by hand"),
    "estimate": ("rssiloc.services.offline.estimate", "offline estimate from a CSV, MCAP or tlog file"),
    "join": ("rssiloc.services.offline.join_cli", "an RSSI log from another device + a flight log (.bin, .ulg, "
             ".tlog) -> CSV"),
    "recorder": ("rssiloc.services.recorder.__main__", "record Zenoh keys into an MCAP file"),
    "recover": ("rssiloc.services.recorder.recover", "rewrite a truncated MCAP recording into a complete one"),
    "replay": ("rssiloc.services.recorder.replay", "republish an MCAP recording on its original keys"),
    "report": ("rssiloc.services.offline.report.__main__", "map and error table of a recording or CSV"),
    "router": ("rssiloc.services.runtime.bus.router", "a Zenoh router (a Python session in router mode)"),
    "fleet-config": ("rssiloc.services.runtime.fleet.config", "the GCS router config for N vehicles (mTLS ACL)"),
    "relay": ("rssiloc.services.relay.__main__", "each sample once over the radio, kept onboard until the GCS has it"),
    "view": ("rssiloc.services.view.__main__", "live Foxglove WebSocket server: map topics and messages from Zenoh"),
    "demo": ("rssiloc.services.demo", "simulator -> ingest -> estimator -> recorder as processes, then a result table"),
    "mavlink": ("rssiloc.services.runtime.mavlink.tools", "the MAVLink dialect: where it is; --install-pymavlink"),
    "planner": ("rssiloc.services.planner.__main__", "closed-loop search: estimates -> waypoints (advisory, --engage)"),
    "status": ("rssiloc.services.status.__main__", "which services are alive on the bus, and their counters (--json)"),
}


def usage() -> str:
    width = max(len(c) for c in COMMANDS)
    lines = ["usage: rssiloc <command> [options]   (rssiloc <command> --help for its options; rssiloc --version)",
             "", "commands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_mod, text) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args:  # a command is required: usage on stderr and exit 2, as argparse does for a missing argument
        print(usage(), file=sys.stderr)
        return 2
    if args[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    if args[0] in ("-V", "--version"):
        print(f"rssiloc {__version__}")
        return 0
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(f"rssiloc: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    return int(module.main(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())

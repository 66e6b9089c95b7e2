"""The Zenoh flags every service takes, and the zenoh.Config they build."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import zenoh


def add_zenoh_args(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("zenoh")
    group.add_argument("--mode", choices=("peer", "client", "router"), default="peer",
                       help="zenoh session mode (default: peer); behind a router use client")
    group.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                       help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    group.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                       help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)")
    group.add_argument("--config", type=Path, metavar="FILE.json5",
                       help="zenoh configuration file; the flags above override it")
    group.add_argument("--no-multicast-scouting", action="store_true",
                       help="disable multicast and gossip scouting: talk only to the endpoints given")


def build_config(
    mode: str = "peer",
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    config_file: Path | None = None,
    no_multicast_scouting: bool = False,
) -> zenoh.Config:
    """A zenoh.Config from the service flags; raises ValueError with a clear message for a bad file."""
    if config_file is not None:
        if not config_file.is_file():
            raise ValueError(f"zenoh config file not found: {config_file}")
        try:
            conf = zenoh.Config.from_file(str(config_file))
        except Exception as exc:  # zenoh raises its own ZError; the message is what a user needs
            raise ValueError(f"bad zenoh config {config_file}: {exc}") from None
    else:
        conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        if mode == "client":
            # A client started before its router waits for it instead of exiting.
            conf.insert_json5("connect/timeout_ms", json.dumps({"client": -1}))
            conf.insert_json5("connect/exit_on_failure", json.dumps({"client": False}))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if no_multicast_scouting:
        conf.insert_json5("scouting/multicast/enabled", "false")
        # Gossip would tell peers about endpoints of others; with explicit endpoints we want nothing implicit.
        conf.insert_json5("scouting/gossip/enabled", "false")
    return conf


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    return build_config(args.mode, args.connect, args.listen, args.config, args.no_multicast_scouting)

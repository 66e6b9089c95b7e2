"""The Zenoh flags every service takes, and the zenoh.Config they build.

Safe defaults: nothing is exposed unless asked. Without flags a service is a peer that listens on loopback only
(`tcp/127.0.0.1:0`; `rssiloc router` on `tcp/127.0.0.1:7447`) with multicast and gossip scouting off, so it talks
only to the endpoints it is given. Listening on another interface is an explicit `--listen`, discovery an explicit
`--multicast-scouting`, or either one a `--config` file. Precedence, per setting (mode, listen, scouting): a flag
given on the command line, else a `--cfg KEY:VALUE`, else the `--config` file's value, else the safe default. Every
flag is unset (None or empty) by default so that a file's value is never overridden by a default nobody typed.
`--cfg KEY:VALUE` (repeatable, as zenoh's own examples take it) sets any other zenoh setting: KEY a config path,
VALUE JSON5, e.g. `--cfg 'transport/unicast/max_links:2'`; it is applied on top of the file and under the explicit
flags, and a bad KEY or VALUE is an argument error (one line, exit 2) before any session opens.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Any

import zenoh

LOOPBACK = "127.0.0.1"
ROUTER_PORT = 7447  # zenoh's well-known router port
# zenoh's own default for listen/endpoints is {router: tcp/[::]:7447, peer: tcp/[::]:0}: every interface
DEFAULT_LISTEN = {"router": [f"tcp/{LOOPBACK}:{ROUTER_PORT}"], "peer": [f"tcp/{LOOPBACK}:0"]}
MODES = ("peer", "client", "router")


def add_zenoh_args(parser: argparse.ArgumentParser, default_mode: str = "peer") -> None:
    """The zenoh flag group; `default_mode` is the mode when neither --mode nor a --config file sets one (a parser
    may change it later with `parser.set_defaults(default_mode=...)`, as `rssiloc router` does)."""
    group = parser.add_argument_group("zenoh")
    group.add_argument("--mode", choices=MODES, default=None,
                       help="zenoh session mode (default: the --config file's, else peer); behind a router use client")
    group.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                       help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable; replaces the file's)")
    group.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                       help="endpoint to listen on, e.g. tcp/10.0.0.2:7447 (repeatable; replaces the file's; "
                            f"default: the file's, else loopback only, tcp/{LOOPBACK}:0, a router "
                            f"tcp/{LOOPBACK}:{ROUTER_PORT})")
    group.add_argument("--config", type=Path, metavar="FILE.json5",
                       help="zenoh configuration file; a flag given explicitly overrides it, defaults never do")
    group.add_argument("--cfg", action="append", default=[], metavar="KEY:VALUE", type=cfg_item,
                       help="any other zenoh setting: a config path and a JSON5 value, e.g. "
                            "'transport/unicast/max_links:2' (repeatable; over the --config file, under the flags)")
    scouting = group.add_mutually_exclusive_group()
    scouting.add_argument("--multicast-scouting", dest="multicast_scouting", action="store_const", const=True,
                          default=None, help="discover peers and routers by UDP multicast and gossip "
                                             "(default: the file's, else off)")
    scouting.add_argument("--no-multicast-scouting", dest="multicast_scouting", action="store_const", const=False,
                          help="no multicast or gossip scouting: talk only to the endpoints given (the default)")
    parser.set_defaults(default_mode=default_mode)


def cfg_item(text: str) -> tuple[str, str]:
    """A `--cfg KEY:VALUE` flag, split at the first ':' (a VALUE such as an endpoint holds ':' itself)."""
    key, sep, value = text.partition(":")
    if not sep or not key.strip() or not value.strip():
        raise argparse.ArgumentTypeError(f"--cfg {text!r}: expected KEY:VALUE, e.g. transport/unicast/max_links:2")
    return key.strip(), value


def _zenoh_reason(exc: BaseException) -> str:
    """zenoh's ZError text as one line: its JSON5 message's last line ("expected ..."), without the source path."""
    text = str(exc).split(" at /", 1)[0]
    inner = re.search(r'msg: "(.*?)", location', text)
    if inner:
        lines = [ln.strip(" |=") for ln in inner.group(1).replace("\\n", "\n").splitlines()]
        text = next((ln for ln in reversed(lines) if ln and not ln.startswith("-->")), text)
    text = re.sub(r'^Str\("(.*)"\)$', r"\1", text.strip())
    return text or type(exc).__name__


def apply_cfg(conf: zenoh.Config, items: list[tuple[str, str]]) -> None:
    """Each `--cfg` KEY:VALUE into `conf` (Config.insert_json5); ValueError with one line for a key zenoh does not
    know or a value that is not JSON5 of the key's type."""
    for key, value in items:
        try:
            conf.insert_json5(key, value)
        except Exception as exc:  # zenoh.ZError; the reason is what the user needs
            raise ValueError(f"--cfg {key}:{value}: {_zenoh_reason(exc)}") from None


def _get(conf: zenoh.Config, key: str) -> Any:
    """A config value as Python; None where neither the file nor anyone set it (zenoh's own default applies)."""
    return json.loads(conf.get_json(key))


def _zenoh_default(key: str) -> Any:
    return _get(zenoh.Config(), key)


def _sets_for_mode(value: Any, default: Any, mode: str) -> bool:
    """Whether a mode-dependent setting (a list/value, or {router:..., peer:..., client:...}) read from a file says
    something for `mode`, rather than being zenoh's built-in default."""
    if value is None or value == default:
        return False
    if isinstance(value, dict) and set(value) <= set(MODES):
        return value.get(mode) is not None
    return True


def _load(config_file: Path | None) -> zenoh.Config:
    if config_file is None:
        return zenoh.Config()
    if not config_file.is_file():
        raise ValueError(f"zenoh config file not found: {config_file}")
    try:
        return zenoh.Config.from_file(str(config_file))
    except Exception as exc:  # zenoh raises its own ZError; the message is what a user needs
        raise ValueError(f"bad zenoh config {config_file}: {exc}") from None


def build_config(
    mode: str | None = None,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    config_file: Path | None = None,
    multicast_scouting: bool | None = None,
    default_mode: str = "peer",
    cfg: list[tuple[str, str]] | None = None,
) -> zenoh.Config:
    """A zenoh.Config from the service flags (None/empty = not given): flag, else `cfg` (KEY, JSON5 VALUE) pairs,
    else file, else the safe default. Raises ValueError with one clear line for a bad file, a bad `cfg` pair or a
    client that could reach nothing."""
    conf = _load(config_file)
    apply_cfg(conf, cfg or [])  # as if the file said it: the explicit flags below still win
    effective = mode or _get(conf, "mode") or default_mode
    if effective not in MODES:
        raise ValueError(f"zenoh mode {effective!r} in {config_file} is not one of {', '.join(MODES)}")
    conf.insert_json5("mode", json.dumps(effective))

    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        if effective == "client":
            # A client started before its router waits for it instead of exiting.
            conf.insert_json5("connect/timeout_ms", json.dumps({"client": -1}))
            conf.insert_json5("connect/exit_on_failure", json.dumps({"client": False}))

    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    else:
        file_listen, builtin = _get(conf, "listen/endpoints"), _zenoh_default("listen/endpoints")
        if not _sets_for_mode(file_listen, builtin, effective):
            # zenoh's built-in default listens on every interface ([::]); ours is loopback. A file's per-mode
            # entries for other modes are kept.
            merged = dict(DEFAULT_LISTEN)
            if file_listen != builtin and isinstance(file_listen, dict):
                merged.update({m: v for m, v in file_listen.items() if v is not None})
            conf.insert_json5("listen/endpoints", json.dumps(merged))

    for key in ("scouting/multicast/enabled", "scouting/gossip/enabled"):
        if multicast_scouting is not None:
            # one switch: gossip tells a peer of endpoints it was not given, as implicit as multicast
            conf.insert_json5(key, json.dumps(multicast_scouting))
        elif _get(conf, key) is None:  # neither flag nor file: off (zenoh's default is on)
            conf.insert_json5(key, "false")

    if effective == "client" and not _get(conf, "scouting/multicast/enabled") \
            and not _has_endpoints(_get(conf, "connect/endpoints"), "client"):
        raise ValueError("--mode client needs --connect ENDPOINT (e.g. tcp/127.0.0.1:7447), a --config file with "
                         "connect/endpoints, or --multicast-scouting")
    return conf


def _has_endpoints(value: Any, mode: str) -> bool:
    if isinstance(value, dict) and set(value) <= set(MODES):
        value = value.get(mode)
    return bool(value)


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    return build_config(args.mode, args.connect, args.listen, args.config, args.multicast_scouting,
                        getattr(args, "default_mode", "peer"), getattr(args, "cfg", None))

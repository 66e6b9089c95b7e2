"""What every service's `main()` shares: common flags, logging, signals, the bus, the liveliness token.

A service module provides `build_parser()` and `run(bus, args, stop)`; `run` declares what it needs, calls
`ready()` (which declares `rssiloc/alive/{service}/{instance}`), and loops until `stop` is set. SIGINT and SIGTERM
set `stop`, so every service finishes its files and closes its session on either.
"""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import json
import logging
import os
import re
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import NoReturn, Protocol

import zenoh

from rssiloc.schemas import keys
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.bus.zenoh_flags import add_zenoh_args, config_from_args

# service_main ends the process itself once a service that opened a session has shut down (exit_now); False
# leaves that to the caller
HARD_EXIT = True


class Ready(Protocol):
    def __call__(self) -> None: ...


RunFn = Callable[[Bus, argparse.Namespace, threading.Event, Ready], int | None]
# Checks a service's parsed flags before any session opens or file is touched: raises ValueError (or
# argparse.ArgumentTypeError) with one line for the user; service_main exits 2 with it.
CheckFn = Callable[[argparse.Namespace], None]


def default_instance() -> str:
    host = re.sub(r"[^A-Za-z0-9_\-]", "-", socket.gethostname())[:40] or "host"
    return f"{host}-{os.getpid()}"


def instance_id(text: str) -> str:
    """An --instance flag: one key chunk (the liveliness token's last chunk)."""
    try:
        return keys.alive("service", text).rsplit("/", 1)[1]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def arg_error(prog: str, message: str) -> int:
    """One line on stderr, exit status 2: what argparse does, without the usage block."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    return 2


def one_line_errors(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Make parser.error() (a bad or missing flag) print one line `PROG: error: MESSAGE` and exit 2, as arg_error."""
    def error(message: str) -> NoReturn:
        parser.exit(2, f"{parser.prog}: error: {message}\n")

    parser.error = error  # type: ignore[method-assign]
    return parser


def add_common_args(parser: argparse.ArgumentParser, zenoh_flags: bool = True) -> None:
    parser.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"),
                        help="logging level (default: INFO)")
    if zenoh_flags:
        parser.add_argument("--instance", type=instance_id, default=None,
                            help="instance id in the liveliness token (default: HOST-PID)")
        add_zenoh_args(parser)


def setup_logging(level: str) -> None:
    logging.basicConfig(level=getattr(logging, level), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def install_stop_handlers(stop: threading.Event) -> None:
    def handler(signum: int, _frame: object) -> None:
        logging.getLogger("rssiloc").info("signal %d: stopping", signum)
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    # SIGUSR1 prints every thread's stack to stderr (the service's log): what a stuck service was doing, before a
    # supervisor's SIGKILL (processes.Proc.stop sends it)
    faulthandler.register(signal.SIGUSR1, all_threads=True)


WAIT_LOG_FIRST_S, WAIT_LOG_MAX_S = 1.0, 30.0  # "waiting for ..." after 1 s, then at doubling intervals up to 30 s
STOP_POLL_S = 0.1  # how often the main thread looks at the stop event while a session opens (signals within 1 s)


def open_bus(config: zenoh.Config, stop: threading.Event, log: logging.Logger) -> Bus | None:
    """The service's session, opened on a worker thread so that SIGINT/SIGTERM still stop the process while zenoh
    waits for an unreachable router (zenoh.open blocks in native code, where Python runs no signal handler). Logs
    what it waits for at doubling intervals; None when `stop` came first (the worker is a daemon: it ends with the
    process). zenoh itself retries the connection with its own exponential backoff (connect/retry)."""
    opened: list[Bus] = []
    failed: list[BaseException] = []

    def worker() -> None:
        try:
            opened.append(Bus.open(config, Counters(log)))
        except BaseException as exc:  # handed to the main thread, which raises it as service_main always did
            failed.append(exc)

    thread = threading.Thread(target=worker, name="zenoh-open", daemon=True)
    thread.start()
    started, next_log = time.monotonic(), WAIT_LOG_FIRST_S  # the wall clock only paces a log line here
    while thread.is_alive():
        if stop.wait(STOP_POLL_S):
            return None
        waited = time.monotonic() - started
        if waited >= next_log:
            log.warning("waiting for %s (%.0f s so far)", ", ".join(connect_endpoints(config)) or "a router",
                        waited)
            next_log = min(next_log * 2, next_log + WAIT_LOG_MAX_S)
    if failed:
        raise failed[0]
    return opened[0]


def connect_endpoints(config: zenoh.Config) -> list[str]:
    """The endpoints a session of `config` connects to (a per-mode setting flattened)."""
    value = json.loads(config.get_json("connect/endpoints"))
    if isinstance(value, dict):
        value = [e for v in value.values() if v for e in v]
    return [str(e) for e in value or []]


def service_main(name: str, parser: argparse.ArgumentParser, run: RunFn, argv: Sequence[str] | None,
                 check: CheckFn | None = None) -> int:
    """Parse and check flags (exit 2 with one line, before any session or file), open the bus, run the service until
    a signal; return the process exit code."""
    args = one_line_errors(parser).parse_args(argv)
    try:
        if check is not None:
            check(args)
        config = config_from_args(args)
    except (ValueError, argparse.ArgumentTypeError) as exc:
        return arg_error(parser.prog, str(exc))
    setup_logging(args.log_level)
    zenoh.try_init_log_from_env()  # RUST_LOG=zenoh=debug (or zenoh_ext=trace): zenoh's own log on stderr
    log = logging.getLogger(f"rssiloc.{name}")
    stop = threading.Event()
    install_stop_handlers(stop)
    instance = args.instance or default_instance()
    bus = open_bus(config, stop, log)
    if bus is None:
        log.info("stopped before the session opened")
        return 0
    try:
        def ready() -> None:
            bus.declare_alive(name, instance)
            log.info("ready (rssiloc/alive/%s/%s)", name, instance)

        code = int(run(bus, args, stop, ready) or 0)
    finally:
        bus.close()
    if not HARD_EXIT:
        return code
    exit_now(code)


def exit_now(code: int) -> NoReturn:
    """End the process with `code` once the service has shut down in order (its files closed, its session closed),
    without the interpreter's finalisation: a zenoh thread still delivering a callback then would take the GIL of a
    finalising interpreter, be unwound by it through Rust frames, and abort the process ("FATAL: exception not
    rethrown", exit -6, seen once in a fresh-clone suite). Logs and stdio are flushed first."""
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)

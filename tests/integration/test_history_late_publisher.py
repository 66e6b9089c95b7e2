"""A publisher that becomes reachable after a history subscriber started (a link that comes up, or comes back after an
outage) is received whole and in order: its cached samples first, then its live ones, none twice
(services/runtime/bus/history_subscriber.py). Before, zenoh-ext's late-publisher query lost the race to the live
stream in about 1 run of 4 here: every cached sample older than the first live one was dropped, with no miss
reported.

Real Zenoh on loopback: two routers, the publisher's and the subscriber's, and a third that links them once the
publisher has filled its cache, while it goes on publishing.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
import zenoh

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample
from rssiloc.services.runtime.bus.processes import free_port
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from tests.harness import Waiter

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]

RUNS = 6
BEFORE = 100  # samples in the publisher's cache before the link comes up
AFTER = 100  # samples published live once it is up


def config(mode: str, listen: list[str] = [], connect: list[str] = []) -> zenoh.Config:  # noqa: B006
    conf = zenoh.Config()
    for key, value in {"mode": mode, "listen/endpoints": listen, "connect/endpoints": connect,
                       "scouting/multicast/enabled": False, "scouting/gossip/enabled": False}.items():
        conf.insert_json5(key, json.dumps(value))
    return conf


@contextmanager
def opened(conf: zenoh.Config) -> Iterator[zenoh.Session]:
    session = zenoh.open(conf)
    try:
        yield session
    finally:
        session.close()


def sample(i: int) -> RssiSample:
    return RssiSample(1_714_554_000_000_000_000 + i * 10_000_000, "v1", 0, 40.8, 29.36, 150.0, 100.0, -60.0 - i % 30)


def one_run() -> list[int]:
    """The sequence of samples (by index) the late-linked subscriber received."""
    pub_port, sub_port = free_port(), free_port()
    pub_ep, sub_ep = f"tcp/127.0.0.1:{pub_port}", f"tcp/127.0.0.1:{sub_port}"
    with opened(config("router", [pub_ep])), opened(config("router", [sub_ep])), \
            opened(config("client", connect=[pub_ep])) as pub_session, \
            opened(config("client", connect=[sub_ep])) as sub_session:
        publisher, subscriber = Bus(pub_session), Bus(sub_session)
        got = Waiter()
        subscriber.subscribe(keys.rssi_all(), RssiSample, got)  # the registry's row: history and recovery
        for i in range(BEFORE):
            publisher.publish(keys.rssi("v1", 0), sample(i))
        live_started = threading.Event()
        done = threading.Event()

        def publish_live() -> None:
            for i in range(BEFORE, BEFORE + AFTER):
                publisher.publish(keys.rssi("v1", 0), sample(i))
                live_started.set()
                if done.wait(0.01):  # paces the live stream (50-100/s) across the link's coming up
                    return

        thread = threading.Thread(target=publish_live, daemon=True)
        thread.start()
        live_started.wait(10)
        with opened(config("router", connect=[pub_ep, sub_ep])):  # the link comes up, the stream going on
            complete = got.wait(lambda: len(got.items) >= BEFORE + AFTER, 30)
            done.set()
            thread.join(10)
            with got.cond:
                seen = [round((m.t_ns - sample(0).t_ns) / 10_000_000) for _k, m in got.items]
            assert complete or seen, "nothing received"
            return seen


def test_a_publisher_reached_late_arrives_whole_in_order_and_once() -> None:
    for run in range(RUNS):
        seen = one_run()
        assert seen == list(range(BEFORE + AFTER)), (run, seen[:3], len(seen))

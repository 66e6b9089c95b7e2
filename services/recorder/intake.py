"""The recorder's subscriptions: the keys of --recover through recovering subscribers (history and gaps), every
other key of --keys live, each message once into the writer's queue with its arrival time."""

from __future__ import annotations

import queue
import time
from collections.abc import Sequence

import zenoh

from rssiloc.services.runtime.bus.zenoh_bus import Bus

Item = tuple[str, str, bytes, int]  # key, encoding, payload, log time (UNIX ns of this computer's clock)


def subscribe(bus: Bus, selected_keys: str, recover: Sequence[str], inbox: queue.SimpleQueue[Item]) -> None:
    """Subscribe to `selected_keys`: the part of it each of `recover` covers with history and recovery, the rest
    live; every message put on `inbox`."""

    def on_sample(sample: zenoh.Sample) -> None:
        inbox.put((str(sample.key_expr), str(sample.encoding), sample.payload.to_bytes(), time.time_ns()))

    selected = zenoh.KeyExpr(selected_keys)
    recovered = []
    for expr in [zenoh.KeyExpr(k) for k in recover]:
        # recover exactly the selected part: the narrower of the two when one includes the other
        narrower = expr if selected.includes(expr) else selected if expr.includes(selected) else None
        if narrower is not None:
            recovered.append(narrower)
            bus.subscribe_raw(str(narrower), on_sample, history=True)
    by_recovery: dict[str, bool] = {}

    def on_live_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        taken = by_recovery.get(key)
        if taken is None:  # once per key: is it already delivered by a recovering subscriber?
            taken = by_recovery[key] = any(expr.intersects(sample.key_expr) for expr in recovered)
        if not taken:
            on_sample(sample)

    bus.subscribe_raw(selected_keys, on_live_sample, history=False)  # live only, whatever row --keys names

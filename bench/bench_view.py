"""`rssiloc view` latency: from a sample put on Zenoh to its message arriving on the Foxglove WebSocket.

A router, `rssiloc view` (its own process, as deployed) and this process on loopback. This process publishes, for
V vehicles, one RssiSample per channel (C channels) every 1/R s and one VehiclePosition per vehicle every 1/P s,
each validated and sent as ingest sends it (the Bus, registry delivery), with t_ns = this host's wall clock at the
put; an independent Foxglove WebSocket client (tests/support/foxglove_ws.py) in a thread subscribes to every
channel and stamps each message's arrival. Latency = arrival - t_ns, for the RSSI messages (the sample itself, JSON)
and for the vehicles' foxglove.LocationFix (derived from the position). Prints p50 / p99 / max and the message
rates. Goal (issue 16): p99 <= 100 ms at 50 vehicles x 4 channels.

    .venv/bin/python -m bench.bench_view [--vehicles 50] [--channels 4] [--rate-hz 1] [--position-hz 5] [--seconds 20]
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample, VehiclePosition
from rssiloc.services.runtime.bus.processes import LocalBus, free_port
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.foxglove import topics
from tests.support.foxglove_ws import FoxgloveClient


def fix_time_ns(fix: Any) -> int:
    """t_ns of a decoded foxglove.LocationFix (protobuf message)."""
    return int(fix.timestamp.seconds) * 10**9 + int(fix.timestamp.nanos)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--vehicles", type=int, default=50)
    parser.add_argument("--channels", type=int, default=4)
    parser.add_argument("--rate-hz", type=float, default=1.0, help="samples per channel per second")
    parser.add_argument("--position-hz", type=float, default=5.0, help="positions per vehicle per second")
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    vehicles = [f"v{i + 1}" for i in range(args.vehicles)]
    with tempfile.TemporaryDirectory() as tmp:
        bus = LocalBus.start_router(Path(tmp))
        try:
            port = free_port()
            view = bus.start("view", "rssiloc", "view", "--port", str(port), "--log-level", "WARNING")
            bus.wait_alive("view", proc=view)
            me = Bus(bus.session)
            rssi_lat: list[int] = []
            fix_lat: list[int] = []
            stop = threading.Event()
            client = FoxgloveClient(f"ws://127.0.0.1:{port}")

            def receive() -> None:
                while not stop.is_set():
                    client.subscribe(list(client.channels))
                    msg = client.poll(0.1)
                    if msg is None:
                        continue
                    if "/rssi/" in msg.topic and not topics.is_map_topic(msg.topic):
                        rssi_lat.append(msg.recv_ns - msg.decoded["t_ns"])
                    elif topics.is_map_topic(msg.topic) and msg.topic.endswith("/position"):
                        fix_lat.append(msg.recv_ns - fix_time_ns(msg.decoded))

            sent = [0]

            def put_round(i: int, rssi: bool) -> None:
                for k, v in enumerate(vehicles):
                    lat, lon = 40.8 + 1e-4 * k, 29.36 + 1e-5 * i
                    me.publish(keys.position(v), VehiclePosition(time.time_ns(), v, lat, lon, 150.0, 100.0))
                    if rssi:
                        sent[0] += args.channels
                        for ch in range(args.channels):
                            me.publish(keys.rssi(v, ch), RssiSample(time.time_ns(), v, ch, lat, lon, 150.0, 100.0,
                                                                    -70.0))

            put_round(0, True)  # every channel exists before the clock starts: the client subscribes to all
            want = args.vehicles * (args.channels + 2)  # rssi keys, position keys, /map/{v}/position
            deadline = time.monotonic() + 30
            while sum(1 for c in client.channels.values() if "/rssi/" in c["topic"] or
                      c["topic"].endswith("/position")) < want and time.monotonic() < deadline:
                client.poll(0.1)
            client.subscribe(list(client.channels))
            thread = threading.Thread(target=receive, daemon=True)
            thread.start()
            time.sleep(1.0)
            rssi_lat.clear()
            fix_lat.clear()
            sent[0] = 0
            step = 1.0 / args.position_hz
            every = max(1, round(args.position_hz / args.rate_hz))
            t0 = time.monotonic()
            i = 0
            while (now := time.monotonic()) - t0 < args.seconds:
                i += 1
                put_round(i, i % every == 0)
                time.sleep(max(0.0, t0 + i * step - time.monotonic()))
            time.sleep(1.0)  # the last ones arrive
            stop.set()
            thread.join(5)
            client.close()
            sent_rssi = sent[0]
            print(f"rssiloc view: {args.vehicles} vehicles x {args.channels} channels at {args.rate_hz:g} Hz "
                  f"+ positions at {args.position_hz:g} Hz, {args.seconds:g} s "
                  f"({(sent_rssi + i * args.vehicles) / (now - t0):.0f} msg/s put on Zenoh)")
            for name, lat in (("RssiSample (JSON)", rssi_lat), ("foxglove.LocationFix of positions", fix_lat)):
                if not lat:
                    print(f"  {name}: nothing received")
                    continue
                ms = np.array(lat) / 1e6
                print(f"  {name:36} n={len(ms):6d}  p50 {np.percentile(ms, 50):6.2f} ms  "
                      f"p99 {np.percentile(ms, 99):6.2f} ms  max {ms.max():7.2f} ms")
            print(f"  received {len(rssi_lat)} of {sent_rssi} RSSI messages sent while measuring")
        finally:
            bus.close()


if __name__ == "__main__":
    main()

"""Recorder and replay throughput over a real router on loopback, separate processes.

A one-hour, 4-channel flight at 1 Hz (14,400 RssiSample + 3,600 VehiclePosition = 18,000 messages) is written to
a source MCAP, replayed with `--max` (one process) into a recorder (another process) through a router (a third),
then the recording is replayed with `--max` into a subscriber. Prints msg/s both ways, plus the rate of a Python
publisher that validates each message (the typical live source). Goals (issue 6): record >= 20k msg/s; replay of
the one-hour flight in < 5 s.

    .venv/bin/python -m bench.bench_recorder [--hours H]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample, ServiceStatus, VehiclePosition
from rssiloc.schemas.validation import encode
from rssiloc.services.recorder.mcap_sink import McapSink
from rssiloc.services.runtime.bus.processes import LocalBus, spawn
from rssiloc.services.runtime.bus.zenoh_bus import Bus

T0 = 1_714_554_000_000_000_000


def flight(hours: float) -> list[tuple[str, object]]:
    out: list[tuple[str, object]] = []
    for s in range(int(hours * 3600)):
        t = T0 + s * 1_000_000_000
        lat, lon = 40.80 + 1e-5 * (s % 500), 29.36 + 1e-5 * (s // 500)
        out.append((keys.position("v1"), VehiclePosition(t, "v1", lat, lon, 150.0, 100.0)))
        for ch in range(4):
            out.append((keys.rssi("v1", ch), RssiSample(t, "v1", ch, lat, lon, 150.0, 100.0, -60.0 - (s % 50))))
    return out


def wait_count(counter: list[int], target: int, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while counter[0] < target:
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--hours", type=float, default=1.0)
    args = parser.parse_args()
    messages = flight(args.hours)
    n = len(messages)
    with tempfile.TemporaryDirectory() as tmp:
        source, out = Path(tmp) / "source.mcap", Path(tmp) / "bench.mcap"
        with McapSink(source) as sink:
            for i, (key, msg) in enumerate(messages):
                sink.write(key, f"application/json;{type(msg).__name__}", encode(msg), T0 + i)
        bus = LocalBus.start_router(Path(tmp))
        try:
            rec = bus.start("recorder", "rssiloc.services.recorder", "--out", str(out), "--status-period-s", "0.05")
            bus.wait_alive("recorder", proc=rec)
            me = Bus(bus.session)
            recorded = [0]
            first_rx: list[float] = []

            def on_status(_k: str, m: ServiceStatus) -> None:
                value = m.counters.get("recorded", 0)
                if value and not first_rx:
                    first_rx.append(time.perf_counter())
                recorded[0] = value

            me.subscribe(keys.status("all", "recorder"), ServiceStatus, on_status)
            t0 = time.perf_counter()
            src = spawn("replay-source", ["rssiloc", "replay", str(source), "--max", *bus.client_flags()],
                        Path(tmp))
            ok = wait_count(recorded, n, 120)
            t_end = time.perf_counter()
            src.wait(60)
            span = t_end - (first_rx[0] if first_rx else t0)
            print(f"record: {recorded[0]}/{n} msgs into the recorder process, {span:.2f} s from first to last "
                  f"status ({n / span:,.0f} msg/s; status period 0.05 s){'' if ok else ' TIMED OUT'}")

            t0 = time.perf_counter()
            for key, msg in messages:
                me.publish(key, msg)
            t_pub = time.perf_counter() - t0
            print(f"live-style source: a Python publisher validating every message: {n / t_pub:,.0f} msg/s")
            rec.stop()
            print(f"recording: {out.stat().st_size / 1e6:.2f} MB for {args.hours:g} h")

            count = [0]

            def on_sample(_sample: object) -> None:
                count[0] += 1

            bus.session.declare_subscriber("rssiloc/v1/**", on_sample)
            t0 = time.perf_counter()
            replay = spawn("replay", ["rssiloc.services.recorder.replay", str(out), "--max", "--keys", "rssiloc/v1/**",
                                      *bus.client_flags()], Path(tmp))
            wait_count(count, 2 * n, 120)  # the recording holds the source pass and the live-style pass
            t_all = time.perf_counter() - t0
            replay.wait(60)
            print(f"replay --max: {count[0]} msgs ({count[0] / n:g} x a {args.hours:g} h flight) received "
                  f"{t_all:.2f} s after the replay process was started ({count[0] / t_all:,.0f} msg/s)")
        finally:
            bus.close()


if __name__ == "__main__":
    main()

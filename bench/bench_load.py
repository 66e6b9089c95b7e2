"""Load: many simulated vehicles through ONE router into ONE GCS estimator; nothing may be lost.

    .venv/bin/python -m bench.bench_load [--vehicles 50] [--channels 4] [--seconds 300] [--method svd] [--procs 4]

Each vehicle flies a circle (radius 400 m, 60 m above ground, one lap in 300 s) round its own transmitter and
"measures" every channel at 1 Hz of source time: RSSI = P0 - 10 n log10(d / d0) + N(0, 4 dB), P0 = -40 dBm at
d0 = 100 m, n = 2.2 (seeded). The samples of 5 simulated minutes (50 x 4 x 300 = 60,000) are published as fast as
they go (accelerated; congestion control BLOCK, so a full router queue slows the publishers instead of dropping) by
`--procs` publisher processes, clients of one `rssiloc router` on loopback (no namespaces, no radio shaping: this
measures the router and the estimator, not the link). One `rssiloc estimator --site gcs` (fixed calibration, so
svd estimates at once) consumes them; an observer session subscribed to rssiloc/*/rssi/* counts what the router
delivered.

Figures: the router's end-to-end throughput (samples/s from the first publish to the observer's last receipt), the
estimator's drain time (until its `samples` status counter reaches the total: no sample lost), and its update
latency (`compute_ms` of every Estimate: p50/p95/max).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Estimate, RssiSample, ServiceStatus
from rssiloc.schemas.validation import decode

T0_NS = 1_750_000_000_000_000_000  # source time of the first sample (any fixed epoch: replays are deterministic)
ORIGIN = (35.7275, -78.6960)  # lat, lon of vehicle 0's transmitter (the paper's Lake Wheeler field, NC)
RADIUS_M, HEIGHT_M, LAP_S = 400.0, 60.0, 300.0
P0_DBM, D0_M, N_EXP, SIGMA_DB = -40.0, 100.0, 2.2, 4.0
M_PER_DEG = 111_320.0
STATUS_PERIOD_S = 5.0  # the estimator's status period (services/estimator/__main__.py): drain time resolution


def vehicle_id(i: int) -> str:
    return f"load{i:03d}"


def samples_of(index: int, channels: int, seconds: int, seed: int = 0) -> list[RssiSample]:
    """The `seconds` x `channels` samples of vehicle `index`, in source-time order (shape: one per channel per s)."""
    rng = np.random.default_rng((seed, index))
    tx_lat = ORIGIN[0] + (index % 10) * 0.02  # transmitters 2.2 km apart: vehicles never share one
    tx_lon = ORIGIN[1] + (index // 10) * 0.02
    k = np.cos(np.radians(tx_lat))
    t = np.arange(seconds, dtype=float)
    ang = 2 * math.pi * t / LAP_S
    east, north = RADIUS_M * np.cos(ang), RADIUS_M * np.sin(ang)
    d = np.hypot(RADIUS_M, HEIGHT_M)  # slant range: constant on a circle round the transmitter
    lats, lons = tx_lat + north / M_PER_DEG, tx_lon + east / (M_PER_DEG * k)
    out = []
    for s in range(seconds):
        for ch in range(channels):
            rssi = P0_DBM - 10 * N_EXP * math.log10(d / D0_M) + rng.normal(0, SIGMA_DB)
            out.append(RssiSample(T0_NS + s * 1_000_000_000, vehicle_id(index), ch, float(lats[s]), float(lons[s]),
                                  100.0 + HEIGHT_M, HEIGHT_M, float(rssi)))
    return out


def publish_worker(endpoint: str, indices: Sequence[int], channels: int, seconds: int, speed: float) -> int:
    """One publisher process: every sample of `indices`, interleaved across vehicles, at `speed` x real time
    (0: as fast as the router takes them)."""
    from rssiloc.services.runtime.bus.processes import client_config
    from rssiloc.services.runtime.bus.zenoh_bus import Bus

    per_vehicle = [samples_of(i, channels, seconds) for i in indices]
    bus = Bus.open(client_config(endpoint))
    try:
        start = time.monotonic()
        n = 0
        # row j: sample j of every vehicle (source second j // channels), as a fleet would produce them
        for j, row in enumerate(zip(*per_vehicle, strict=True)):
            if speed > 0 and j % channels == 0:
                ahead = start + (j // channels) / speed - time.monotonic()
                if ahead > 0:
                    time.sleep(ahead)  # pacing the source clock, not waiting for readiness
            for s in row:
                bus.publish(keys.rssi(s.vehicle, s.channel), s, cache=seconds)  # as ingest: a cache
                n += 1
        # a round trip behind the puts on the same link: once it returns, the router has every put (closing at once
        # could drop what is still queued in this session)
        list(bus.session.liveliness().get(f"{keys.ALIVE_PREFIX}/**", timeout=30.0))
        print(f"published {n} samples in {time.monotonic() - start:.2f} s", flush=True)
    finally:
        bus.session.close()
    return 0


@dataclass
class Watch:
    """What the observer session saw: sample arrivals, estimates, and the estimator's status counters."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    received: int = 0
    first_s: float = 0.0
    last_s: float = 0.0
    compute_ms: list[float] = field(default_factory=list)
    last_estimate_s: float = 0.0
    estimator_samples: int = 0
    estimator_counters: dict[str, int] = field(default_factory=dict)
    drained_s: float = 0.0

    def on_sample(self, _sample: object) -> None:
        now = time.monotonic()
        with self.lock:
            if self.received == 0:
                self.first_s = now
            self.received += 1
            self.last_s = now

    def on_estimate(self, sample: object) -> None:
        est = decode(Estimate, sample.payload.to_bytes())  # type: ignore[attr-defined]
        if est.compute_ms is not None:
            with self.lock:
                self.compute_ms.append(est.compute_ms)
                self.last_estimate_s = time.monotonic()

    def on_status(self, sample: object) -> None:
        st = decode(ServiceStatus, sample.payload.to_bytes())  # type: ignore[attr-defined]
        with self.lock:
            self.estimator_counters = dict(st.counters)
            n = st.counters.get("samples", 0)
            if n > self.estimator_samples:
                self.estimator_samples = n
                self.drained_s = time.monotonic()


@dataclass
class LoadResult:
    total: int
    received: int
    estimator_samples: int
    publish_s: float  # first publisher start to last publisher exit
    router_throughput: float  # samples/s: observer's first to last receipt
    drain_s: float  # start of publishing to the estimator's status showing every sample (status period resolution)
    last_estimate_s: float  # start of publishing to the last estimate received: the estimator's real drain time
    compute_ms: list[float]
    counters: dict[str, int]

    def lines(self) -> list[str]:
        ms = np.asarray(self.compute_ms) if self.compute_ms else np.zeros(1)
        return [
            f"samples published {self.total}, router delivered {self.received} to the observer, "
            f"estimator counted {self.estimator_samples} (lost: {self.total - self.estimator_samples})",
            f"publishing took {self.publish_s:.1f} s; router end-to-end throughput {self.router_throughput:,.0f} "
            "samples/s",
            f"estimator drained all samples {self.drain_s:.1f} s after publishing began "
            f"(~{self.estimator_samples / max(self.drain_s, 1e-9):,.0f} samples/s; status every "
            f"{STATUS_PERIOD_S:.0f} s); its last estimate arrived {self.last_estimate_s:.1f} s after publishing began",
            f"estimator counters: {self.counters}",
            f"estimator update latency compute_ms over {len(self.compute_ms)} estimates: p50 "
            f"{np.percentile(ms, 50):.2f}, p95 {np.percentile(ms, 95):.2f}, max {ms.max():.2f}",
        ]


def run_load(vehicles: int, channels: int, seconds: int, method: str = "svd", procs: int = 4, speed: float = 10.0,
             log_dir: Path | None = None, stall_s: float = 30.0) -> LoadResult:
    """Start a router, one estimator and `procs` publishers on loopback; wait until the estimator has every sample."""
    from rssiloc.services.runtime.bus.processes import LocalBus

    log_dir = log_dir or Path(tempfile.mkdtemp(prefix="rl-load-"))
    total = vehicles * channels * seconds
    bus = LocalBus.start_router(log_dir)
    watch = Watch()
    keep = [bus.session.declare_subscriber(keys.rssi_all(), watch.on_sample),
            bus.session.declare_subscriber(keys.estimate_all(), watch.on_estimate),
            bus.session.declare_subscriber(keys.status("all", "estimator"), watch.on_status)]
    try:
        est = bus.start("estimator", "rssiloc.services.estimator", "--site", "gcs", "--method", method,
                        "--p0", str(P0_DBM), "--d0", str(D0_M), "--n", str(N_EXP), "--log-level", "WARNING",
                        "--instance", "load")
        bus.wait_alive("estimator", 1, 60, est)
        start = time.monotonic()
        groups = [list(range(vehicles))[i::procs] for i in range(procs) if list(range(vehicles))[i::procs]]
        pubs = [bus.start(f"publisher-{i}", "bench.bench_load", "--worker", ",".join(map(str, g)),
                          "--channels", str(channels), "--seconds", str(seconds), "--speed", str(speed))
                for i, g in enumerate(groups)]
        for p in pubs:
            code = p.wait(seconds / speed + 120 if speed > 0 else 300)
            if code != 0:
                raise RuntimeError(f"{p.name} exited with {code}:\n{p.log()}")
        publish_s = time.monotonic() - start
        seen, progress_s = -1, time.monotonic()
        while watch.estimator_samples < total:
            if not est.running():
                raise RuntimeError(f"the estimator exited:\n{est.log()}")
            if watch.estimator_samples != seen:
                seen, progress_s = watch.estimator_samples, time.monotonic()
            elif time.monotonic() - progress_s > stall_s:
                break  # no progress for stall_s: what is missing is lost
            time.sleep(0.2)  # polling a counter with a deadline, not waiting for readiness
        with watch.lock:
            span = watch.last_s - watch.first_s
            return LoadResult(total, watch.received, watch.estimator_samples, publish_s,
                              watch.received / span if span > 0 else 0.0, watch.drained_s - start,
                              watch.last_estimate_s - start, list(watch.compute_ms), dict(watch.estimator_counters))
    finally:
        for k in keep:
            k.undeclare()
        bus.close()


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.bench_load", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--vehicles", type=int, default=50)
    p.add_argument("--channels", type=int, default=4)
    p.add_argument("--seconds", type=int, default=300, help="simulated seconds at 1 Hz per channel (default 300)")
    p.add_argument("--method", default="svd", help="estimator method(s), e.g. svd or ml (default svd)")
    p.add_argument("--procs", type=int, default=4, help="publisher processes (default 4)")
    p.add_argument("--speed", type=float, default=10.0,
                   help="source time acceleration, x real time (default 10: 5 min in 30 s); 0 = as fast as possible")
    p.add_argument("--worker", metavar="INDICES", help=argparse.SUPPRESS)
    p.add_argument("--mode", default="client", help=argparse.SUPPRESS)  # LocalBus.start passes the client flags
    p.add_argument("--connect", action="append", default=[], help=argparse.SUPPRESS)
    p.add_argument("--no-multicast-scouting", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.worker is not None:
        return publish_worker(a.connect[0], [int(i) for i in a.worker.split(",")], a.channels, a.seconds, a.speed)
    print(f"load: {a.vehicles} vehicles x {a.channels} channels x {a.seconds} s at 1 Hz = "
          f"{a.vehicles * a.channels * a.seconds} samples at {a.speed:g}x real time, method {a.method}, "
          f"{a.procs} publisher processes, "
          "one router and one estimator on loopback", flush=True)
    res = run_load(a.vehicles, a.channels, a.seconds, a.method, a.procs, a.speed)
    for line in res.lines():
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())

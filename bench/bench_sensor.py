"""rssiloc sensor throughput on one core: rtl_power CSV lines and raw cu8 IQ at 2.4 MS/s, each through the code
the service runs (line splitting, parsing and band integration; file reading, cu8 decoding, windowed FFT and band
power), against what the receiver produces in real time. Prints figures; never passes or fails on time.

    OMP_NUM_THREADS=1 .venv/bin/python -m bench.bench_sensor [--seconds 10] [--channels 8]

Real time: rtl_power over a 24 MHz sweep (10 hops of 2.4 MHz, 4096 bins each, `-i 1`) prints 10 lines/s; an
RTL-SDR at 2.4 MS/s gives 2.4 M complex samples (4.8 MB of cu8) per second.
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.sensor.bands import Band
from rssiloc.services.sensor.iq import ChannelPower
from rssiloc.services.sensor.lines import LineSplitter
from rssiloc.services.sensor.rtl_power import MAX_LINE, band_powers_db, parse_line
from rssiloc.services.sensor.sources import IqSource

FS, FC = 2.4e6, 433.92e6
RTL_POWER_LINES_PER_S = 10  # a 24 MHz sweep at -i 1
BINS = 4096


def rtl_power_bench(n_lines: int, channels: int) -> float:
    """Lines per second through splitting, parsing and integration of `channels` bands per hop."""
    rng = np.random.default_rng(0)
    low = 433_000_000
    bands = [Band(c, low + 150e3 + c * 250e3, 25e3) for c in range(channels)]
    lines = []
    for k in range(50):
        values = ", ".join(f"{v:.2f}" for v in rng.normal(-45, 3, BINS))
        lines.append(f"2024-05-01, 09:00:{k % 60:02d}, {low}, {low + 2_400_000}, 585.94, 5, {values}\n")
    blob = "".join(lines).encode()
    splitter = LineSplitter(max_line=MAX_LINE)
    t0 = time.perf_counter()
    done = 0
    while done < n_lines:
        for line in splitter.feed(blob):
            band_powers_db(parse_line(line), bands)
            done += 1
    return done / (time.perf_counter() - t0)


def iq_bench(seconds: float, channels: int) -> tuple[float, int]:
    """Seconds of 2.4 MS/s cu8 processed per wall second (IqSource from a file, the service's path), readings."""
    bands = [Band(c, FC - 1e6 + c * 250e3, 25e3) for c in range(channels)]
    rng = np.random.default_rng(1)
    chunk = rng.integers(0, 256, size=2 * int(FS), dtype=np.uint8).tobytes()  # one second
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "capture.cu8"
        with open(path, "wb") as f:
            for _ in range(round(seconds)):
                f.write(chunk)
        power = ChannelPower(FS, FC, bands, 1024, max(1, round(0.1 * FS / 1024)))
        source = IqSource(str(path), "cu8", power, Counters(logging.getLogger("bench")), start_ns=0)
        t0 = time.perf_counter()
        readings = 0
        while (got := source.poll(lambda: 0)) is not None:
            readings += len(got)
        wall = time.perf_counter() - t0
        source.close()
    return round(seconds) / wall, readings


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=10.0, help="seconds of IQ (default 10)")
    p.add_argument("--channels", type=int, default=8, help="bands per hop / per capture (default 8)")
    args = p.parse_args()
    print("$ OMP_NUM_THREADS=1 .venv/bin/python -m bench.bench_sensor "
          f"--seconds {args.seconds:g} --channels {args.channels}")
    with threadpool_limits(1):
        lps = rtl_power_bench(2000, args.channels)
        rt, readings = iq_bench(args.seconds, args.channels)
    print(f"rtl_power: {lps:,.0f} lines/s of {BINS} bins, {args.channels} bands each "
          f"({lps * BINS / 1e6:.1f} M bins/s): {lps / RTL_POWER_LINES_PER_S:,.0f}x real time "
          f"({RTL_POWER_LINES_PER_S} lines/s, a 24 MHz sweep at -i 1)")
    print(f"IQ cu8 at 2.4 MS/s, FFT 1024 + Hann, {args.channels} bands, 0.1 s readings: {rt:.1f}x real time "
          f"({args.seconds:g} s of samples, {readings} readings, one core)")


if __name__ == "__main__":
    main()

"""The cost of ingest's command gate per command (issue 24 item 1; goal <= 1 ms): `Gate.admit` (the command's
HMAC-SHA256, unless --no-key; numbers, sequence, rate) plus `Gate.check` (altitude, speed, turn, the target, the
straight path from the fix and the loiter circle in the fence) on one command, for a fence of V vertices (a star
polygon of radius 1-2 km) with one no-go zone, the target and the aircraft inside it (the whole test runs: nothing
refused early). Prints microseconds per command, median and p99 of `--repeats` batches.

    .venv/bin/python -m bench.bench_gate [--vertices 20] [--commands 2000] [--repeats 7] [--no-key]
"""

from __future__ import annotations

import argparse
import hashlib
import time

import numpy as np

from rssiloc.schemas.messages import GuidanceCommand
from rssiloc.services.ingest.gate import Envelope, Gate
from rssiloc.services.runtime.fleet import command_auth
from rssiloc.services.runtime.geo.fence import Fence, parse_fence
from rssiloc.services.runtime.geo.frame import LocalFrame

S = 1_000_000_000
T0 = 1_700_000_000 * S
LAT0, LON0 = 40.8, 29.36


def star_fence(vertices: int, seed: int = 0) -> Fence:
    rng = np.random.default_rng(seed)
    frame = LocalFrame(LAT0, LON0)
    angles = np.sort(rng.uniform(0, 2 * np.pi, vertices))
    radii = rng.uniform(1000.0, 2000.0, vertices)
    x, y = np.append(radii * np.cos(angles), radii[0] * np.cos(angles[0])), \
        np.append(radii * np.sin(angles), radii[0] * np.sin(angles[0]))
    lat, lon = frame.to_geodetic(x, y)
    hx, hy = np.array([-500.0, -400.0, -400.0, -500.0, -500.0]), np.array([-50.0, -50.0, 50.0, 50.0, -50.0])
    hlat, hlon = frame.to_geodetic(hx, hy)

    def feature(la: np.ndarray, lo: np.ndarray, props: dict[str, str]) -> dict[str, object]:
        ring = [[float(b), float(a)] for a, b in zip(la, lo, strict=True)]
        ring[-1] = ring[0]
        return {"type": "Feature", "properties": props, "geometry": {"type": "Polygon", "coordinates": [ring]}}

    return parse_fence({"type": "FeatureCollection",
                        "features": [feature(lat, lon, {}), feature(hlat, hlon, {"rssiloc": "no-go"})]})


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--vertices", type=int, default=20)
    p.add_argument("--commands", type=int, default=2000)
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--no-key", action="store_true", help="unsigned commands (--insecure-commands): no HMAC")
    args = p.parse_args()
    key = None if args.no_key else hashlib.sha256(b"bench").digest()
    fence = star_fence(args.vertices)
    frame = LocalFrame(LAT0, LON0)
    tlat, tlon = frame.to_geodetic(np.array([300.0]), np.array([200.0]))
    here = (T0, LAT0, LON0)
    per: list[float] = []
    for r in range(args.repeats):
        gate = Gate(Envelope(fence, 20.0, 100.0), rate_hz=1e9, burst=10**9, key=key)  # the rate never refuses
        cmds = [GuidanceCommand(T0, "v1", i + 1, float(tlat[0]), float(tlon[0]), 40.0, 0.0, 8.0, 0, "planner")
                for i in range(args.commands)]
        if key is not None:
            cmds = [command_auth.sign(c, key) for c in cmds]
        t0 = time.perf_counter()
        for c in cmds:
            if gate.admit(c, T0 + r) is not None or gate.check(c, here, T0, False) is not None:
                raise SystemExit(f"refused: {gate.admit(c, T0)} {gate.check(c, here, T0, False)}")
        per.append((time.perf_counter() - t0) / args.commands * 1e6)
    print(f"gate: {np.median(per):.0f} us per command (median of {args.repeats} x {args.commands}; p99 batch "
          f"{np.percentile(per, 99):.0f} us), fence of {args.vertices} vertices + a 4-vertex no-go zone, "
          f"{'unsigned' if key is None else 'HMAC-SHA256 verified'}; goal <= 1000 us")


if __name__ == "__main__":
    main()

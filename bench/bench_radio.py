"""Bytes per sample on the radio, and what a 57,600 bit/s link can carry, before and after the relay (issue 17).

Two routers as processes on loopback, the radio between them a byte-counting TCP forwarder (tests' RadioProxy, not
rate-limited here). "before": deploy/uav-router.json5 + gcs-router.json5, samples published as ingest publishes
them (an AdvancedPublisher per channel key, JSON) and a GCS subscriber on the raw keys. "after": deploy/relay/'s
routers, `rssiloc relay` at each end, the same publisher and subscriber. One scan of C channels a second, as the
sensor reports, for --scans scans (time compressed by --speed, the relay's batching still one scan per batch);
the idle traffic (keep-alives, liveliness) is measured for as long without samples and subtracted. MAVLink's bytes
per sample: one RSSI_SCAN frame (8 channel slots, position) per scan, plus ATTITUDE for the same content.

    .venv/bin/python -m bench.bench_radio [--channels 8] [--scans 120]
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from pathlib import Path

import zenoh

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample
from rssiloc.services.runtime.bus.processes import LivelinessWatch, Proc, client_config, free_port, spawn
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from tests.support.radio_proxy import RadioProxy

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"
T0 = 1_714_554_000_000_000_000
LINK_BPS = 57_600
QUIET = ("--no-multicast-scouting",)


def sample(k: int, channel: int) -> RssiSample:
    lat, lon = 407_000_000 + 90 * k, -740_000_000 - 50 * k
    return RssiSample(T0 + k * 1_000_000_000, "v1", channel, lat / 1e7, lon / 1e7, (120_000 + k) / 1000.0,
                      (40_000 + k) / 1000.0, (-7000 - 37 * ((k * 7 + channel) % 200)) / 100.0,
                      (k % 40) - 20.0 + 0.37, 2.5, (k * 3.1) % 360)


def mavlink_bytes() -> tuple[int, int]:
    """One RSSI_SCAN and one ATTITUDE frame's bytes on the wire (MAVLink 2, unsigned)."""
    from rssiloc.services.runtime.mavlink.dialect import load

    m = load()
    mav = m.MAVLink(None, srcSystem=1, srcComponent=191)
    scan = m.MAVLink_rssi_scan_message(T0 // 1000, 407_000_000, -740_000_000, 120_000, 40_000, [-7150] * 8)
    attitude = m.MAVLink_attitude_message(1000, 0.1, -0.05, 1.2, 0.01, 0.01, 0.01)
    return len(scan.pack(mav)), len(attitude.pack(mav))


def measure(relayed: bool, channels: int, scans: int, gap_s: float, work: Path) -> float:
    """Radio bytes per sample (aircraft to ground), idle traffic subtracted."""
    procs: list[Proc] = []
    sessions: list[zenoh.Session] = []
    gcs_port = free_port()
    radio = RadioProxy(target=gcs_port, bps=1e9).start()
    base = DEPLOY / "relay" if relayed else DEPLOY
    uav_sock, gcs_sock = f"unixsock-stream/{work}/uav.sock", f"unixsock-stream/{work}/gcs.sock"
    try:
        procs.append(spawn("gcs-router", ["rssiloc", "router", "--config", str(base / "gcs-router.json5"),
                                          "--listen", gcs_sock, "--listen", f"tcp/127.0.0.1:{gcs_port}", *QUIET],
                           work))
        procs.append(spawn("uav-router", ["rssiloc", "router", "--config", str(base / "uav-router.json5"),
                                          "--listen", uav_sock, "--connect", f"tcp/127.0.0.1:{radio.port}", *QUIET],
                           work))
        while not (Path(f"{work}/uav.sock").exists() and Path(f"{work}/gcs.sock").exists()):
            time.sleep(0.05)
        air, ground = zenoh.open(client_config(uav_sock)), zenoh.open(client_config(gcs_sock))
        sessions += [air, ground]
        watch = LivelinessWatch()
        watch.attach(ground)
        if relayed:
            for role, sock in (("onboard", uav_sock), ("gcs", gcs_sock)):
                procs.append(spawn(f"relay-{role}", [
                    "rssiloc", "relay", "--role", role, "--vehicle", "v1", "--store", str(work / f"store-{role}"),
                    "--status-period-s", "3600", "--mode", "client", "--connect", sock, *QUIET], work))
            watch.wait("relay", 2, 60, procs)
        got = threading.Semaphore(0)
        Bus(ground).subscribe(keys.rssi_all("v1"), RssiSample, lambda _k, _s: got.release())
        pub = Bus(air)
        for ch in range(channels):  # declare the publishers (and their routing) before counting
            pub.publish(keys.rssi("v1", ch), sample(0, ch))
        for _ in range(channels):
            assert got.acquire(timeout=30)
        time.sleep(2.0)
        idle_from, idle_bytes = time.monotonic(), radio.bytes_up
        time.sleep(scans * gap_s)
        idle_rate = (radio.bytes_up - idle_bytes) / (time.monotonic() - idle_from)
        start, before = time.monotonic(), radio.bytes_up
        for k in range(1, scans + 1):
            for ch in range(channels):
                pub.publish(keys.rssi("v1", ch), sample(k, ch))
            time.sleep(gap_s)
        for _ in range(scans * channels):
            assert got.acquire(timeout=60)
        time.sleep(1.0)
        elapsed = time.monotonic() - start
        return (radio.bytes_up - before - idle_rate * elapsed) / (scans * channels)
    finally:
        for s in sessions:
            s.close()
        for p in reversed(procs):
            p.stop()
        radio.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--channels", type=int, default=8)
    parser.add_argument("--scans", type=int, default=120)
    parser.add_argument("--gap-s", type=float, default=0.3, help="wall time between scans (> the relay's 0.2 s hold)")
    args = parser.parse_args()
    scan, attitude = mavlink_bytes()
    rows = [("MAVLink RSSI_SCAN (8 slots, position)", scan / args.channels),
            ("MAVLink RSSI_SCAN + ATTITUDE (same content)", (scan + attitude) / args.channels)]
    with tempfile.TemporaryDirectory() as tmp:
        for relayed, name in ((False, "before: JSON samples over the routers"),
                              (True, "after: rssiloc relay batches")):
            work = Path(tmp) / ("relay" if relayed else "json")
            work.mkdir()
            rows.append((name, measure(relayed, args.channels, args.scans, args.gap_s, work)))
    print(f"{args.channels} channels, one scan a second; radio {LINK_BPS} bit/s = {LINK_BPS // 8} B/s")
    print(f"{'':48} {'B/sample':>9} {'x RSSI_SCAN':>12} {'samples/s':>10} {'channels at 1 Hz':>17}")
    for name, per in rows:
        rate = LINK_BPS / 8 / per
        print(f"{name:48} {per:9.1f} {per / rows[0][1]:12.2f} {rate:10.0f} {rate:17.0f}")


if __name__ == "__main__":
    main()

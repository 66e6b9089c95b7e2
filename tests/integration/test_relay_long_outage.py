"""The thin link past 30 seconds: a 10-minute outage and a GCS relay restart lose nothing, one copy
crosses the radio, live data first.

Two routers on loopback with the relay deployment's configs (deploy/relay/: raw sample keys denied on the radio),
the radio between them a rate-limited, cuttable, byte-counting TCP forwarder (tests/support/radio_proxy.py). Time is
compressed: the aircraft's scans come SPEED times faster than real time and the link's rate is SPEED x 57,600 bit/s,
so the outage's bytes take the same share of the link as in real time (fixed latencies, such as the routers'
redial, shrink in flight seconds). The aircraft side is a test publisher of RssiSamples, as ingest publishes them
(an AdvancedPublisher with the registry's cache); the ground has the GCS relay, a recorder and an AdvancedSubscriber
(history + recovery) like the GCS estimator's.
"""

from __future__ import annotations

import functools
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
import zenoh

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample, ServiceStatus
from rssiloc.services.relay.store import BatchStore
from rssiloc.services.runtime.bus.processes import LivelinessWatch, Proc, client_config, free_port
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.recording import read_recording
from tests.harness import Waiter, wait_until
from tests.support.processes import spawn
from tests.support.radio_proxy import RadioProxy

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

DEPLOY = Path(__file__).resolve().parents[2] / "deploy" / "relay"
SPEED = 40.0  # flight seconds per wall second
LINK_BPS = 57_600 * SPEED
CHANNELS = 2
BEFORE_S, OUTAGE_S, AFTER_S = 60, 600, 1140  # flight seconds: live, the outage, live again: 30 minutes in all
T0 = 1_714_554_000_000_000_000
QUIET = ("--no-multicast-scouting",)


def sample(k: int, channel: int) -> RssiSample:
    """Scan k's reading of `channel`: MAVLink integers divided as ingest divides them."""
    lat, lon = 407_000_000 + 90 * k, -740_000_000 - 50 * (k % 300)
    return RssiSample(T0 + k * 1_000_000_000, "v1", channel, lat / 1e7, lon / 1e7, (120_000 + k) / 1000.0,
                      (40_000 + k) / 1000.0, (-7000 - 13 * ((k * 7 + channel) % 200)) / 100.0,
                      (k % 40) - 20.0, 2.5, float(k % 360))


class Ground:
    """What a GCS consumer sees: every (channel, t_ns) and how often, and when it arrived (monotonic)."""

    def __init__(self) -> None:
        self.seen: Counter[tuple[int, int]] = Counter()
        self.arrived: dict[tuple[int, int], float] = {}
        self.lock = threading.Lock()

    def __call__(self, _key: str, s: RssiSample) -> None:
        with self.lock:
            self.seen[(s.channel, s.t_ns)] += 1
            self.arrived.setdefault((s.channel, s.t_ns), time.monotonic())

    def has(self, scans: range) -> bool:
        with self.lock:
            return all((ch, T0 + k * 1_000_000_000) in self.seen for k in scans for ch in range(CHANNELS))


def relay(name: str, role: str, socket: str, store: Path, logs: Path) -> Proc:
    return spawn(name, ["rssiloc", "relay", "--role", role, "--vehicle", "v1", "--store", str(store),
                        "--link-bps", str(LINK_BPS), "--chunk-s", str(1.0 / SPEED),  # compressed as the link
                        "--instance", name, "--status-period-s", "0.5",
                        "--mode", "client", "--connect", socket, *QUIET], logs)


def test_a_ten_minute_outage_and_a_gcs_restart_lose_nothing_and_one_copy_crosses(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    uav_sock, gcs_sock = f"unixsock-stream/{tmp_path}/uav.sock", f"unixsock-stream/{tmp_path}/gcs.sock"
    gcs_port = free_port()
    radio = RadioProxy(target=gcs_port, bps=LINK_BPS).start()
    procs: list[Proc] = []
    sessions: list[zenoh.Session] = []
    landed = threading.Event()  # set when the test ends: the flight thread stops
    try:
        procs.append(spawn("gcs-router", ["rssiloc", "router", "--config", str(DEPLOY / "gcs-router.json5"),
                                          "--listen", gcs_sock, "--listen", f"tcp/127.0.0.1:{gcs_port}", *QUIET],
                           logs))
        procs.append(spawn("uav-router", ["rssiloc", "router", "--config", str(DEPLOY / "uav-router.json5"),
                                          "--listen", uav_sock, "--connect", f"tcp/127.0.0.1:{radio.port}", *QUIET],
                           logs))
        wait_until(lambda: Path(f"{tmp_path}/uav.sock").exists() and Path(f"{tmp_path}/gcs.sock").exists(), 30,
                   "routers listening", procs)
        air, ground_session = zenoh.open(client_config(uav_sock)), zenoh.open(client_config(gcs_sock))
        sessions += [air, ground_session]
        watch = LivelinessWatch()
        watch.attach(ground_session)
        onboard = relay("onboard", "onboard", uav_sock, tmp_path / "onboard-store", logs)
        gcs = relay("gcs", "gcs", gcs_sock, tmp_path / "gcs-store", logs)
        recorder = spawn("recorder", ["rssiloc", "recorder", "--out", str(tmp_path / "gcs.mcap"),
                                      "--mode", "client", "--connect", gcs_sock, *QUIET], logs)
        procs += [onboard, gcs, recorder]
        watch.wait("relay", 2, 60, [onboard, gcs])
        watch.wait("recorder", 1, 60, [recorder])
        ground = Ground()
        gbus, abus = Bus(ground_session), Bus(air)
        gbus.subscribe(keys.rssi_all("v1"), RssiSample, ground)
        status = Waiter()
        gbus.subscribe(keys.status("v1", "relay-gcs"), ServiceStatus, status)

        total = BEFORE_S + OUTAGE_S + AFTER_S
        published = threading.Event()
        sent_at: dict[int, float] = {}
        restore_wall: list[float] = []

        def fly() -> None:
            start = time.monotonic()
            for k in range(total):
                if landed.wait(max(0.0, start + k / SPEED - time.monotonic())):  # the flight's pace; a failed
                    return  # test ends it
                if k == BEFORE_S:
                    radio.cut()
                if k == BEFORE_S + OUTAGE_S:
                    radio.restore()
                    restore_wall.append(time.monotonic())
                sent_at[k] = time.monotonic()
                for ch in range(CHANNELS):
                    abus.publish(keys.rssi("v1", ch), sample(k, ch))
            published.set()

        flight = threading.Thread(target=fly, daemon=True)
        flight.start()
        wait_until(lambda: ground.has(range(BEFORE_S - 5)), 60, "live samples before the outage", procs)
        bytes_before_outage = radio.bytes_up
        assert published.wait(total / SPEED + 30)
        wait_until(lambda: ground.has(range(total)), 90, lambda: f"catch-up: {len(ground.seen)} of "
                   f"{total * CHANNELS} samples; gcs status {status.items[-1:]}",
                   procs)
        # 100% at the ground consumer, each exactly once: the raw keys never crossed, only the relay's copy
        assert len(ground.seen) == total * CHANNELS and set(ground.seen.values()) == {1}
        outage = range(BEFORE_S, BEFORE_S + OUTAGE_S)
        after = range(BEFORE_S + OUTAGE_S, total)
        restored_at = min(ground.arrived[(0, T0 + k * 1_000_000_000)] for k in after)  # live again
        link_back_at = min(t for t in ground.arrived.values() if t >= restore_wall[0])  # the routers redialled
        caught_up_at = max(ground.arrived[(ch, T0 + k * 1_000_000_000)] for k in outage for ch in range(CHANNELS))
        with BatchStore(tmp_path / "onboard-store") as store_copy:
            stored = {seq: store_copy.get(seq) or b"" for seq in store_copy.seqs()}
        outage_bytes = sum(len(p) for p in stored.values()) * OUTAGE_S / total
        physical_s = outage_bytes * 8 / LINK_BPS
        catch_up_s = caught_up_at - link_back_at
        # live data first: once the routers had redialled (the first scan after the outage arrived), each later scan
        # reached the ground within 2 s (of real time) of being sent, while the history trickled behind
        live = [k for k in after if sent_at[k] >= restored_at]
        live_lag_flight_s = max((ground.arrived[(0, T0 + k * 1_000_000_000)] - sent_at[k] for k in live),
                                default=float("inf")) * SPEED
        redial_s = link_back_at - restore_wall[0]
        n = total * CHANNELS
        print(f"\nradio: {radio.bytes_up} B up for {n} samples ({radio.bytes_up / n:.1f} B/sample, all traffic), "
              f"{radio.bytes_down} B down; outage history {outage_bytes:.0f} B, physical "
              f"limit {physical_s:.2f} s, catch-up {catch_up_s:.2f} s wall ({catch_up_s / max(physical_s, 1e-9):.1f}x)"
              f"; redial {redial_s:.1f} s wall; live lag after it <= {live_lag_flight_s:.1f} flight s")
        # the history moved at the link's rate: within 2x the physical limit, plus the fixed latency of a query and
        # of writing the batches, which compressing time does not shrink (0.1-0.4 s here; 1.13 s once with the suite
        # beside two benchmarks on this 2-core machine: the slack is for a loaded machine, not a speed figure)
        assert catch_up_s <= 2 * physical_s + 3.0
        assert len(live) > AFTER_S / 4
        assert live_lag_flight_s <= 2.0 * SPEED  # scaled: 2 s of real time
        assert bytes_before_outage > 0

        # a GCS relay restart after 30 minutes of flight: it serves its consumers from its own store, so nothing
        # crosses the radio again; then a GCS that lost its store (a new laptop): everything comes back once over
        # the radio (the link compresses it: 0.5-1.2x the stored bytes), and both consumers there are served from
        # that one copy
        stored_bytes = sum(len(p) for p in stored.values())
        current = gcs
        for name, store_dir, most, least in (("gcs2", "gcs-store", 0.1, 0.0), ("gcs3", "gcs-new-store", 1.2, 0.5)):
            current.stop()
            procs.remove(current)
            radio_before, began = radio.bytes_up, time.monotonic()
            current = relay(name, "gcs", gcs_sock, tmp_path / store_dir, logs)
            procs.append(current)
            consumers = [Ground(), Ground()]
            for consumer in consumers:
                late_session = zenoh.open(client_config(gcs_sock))
                sessions.append(late_session)
                Bus(late_session).subscribe(keys.rssi_all("v1"), RssiSample, consumer)
            for consumer in consumers:
                wait_until(functools.partial(consumer.has, range(total)), 60, f"after the restart as {name}", procs)
                assert len(consumer.seen) == total * CHANNELS and set(consumer.seen.values()) == {1}
            crossed = radio.bytes_up - radio_before
            print(f"{name}: {crossed} B crossed the radio in {time.monotonic() - began:.1f} s for a store of "
                  f"{stored_bytes} B")
            assert least * stored_bytes <= crossed <= most * stored_bytes + 4096, (name, crossed, stored_bytes)

        recorder.stop()
        recorded = {(m.message().channel, m.message().t_ns) for m in read_recording(tmp_path / "gcs.mcap",
                                                                                     [keys.rssi_all("v1")])}
        # the recording has every sample, without a gap (what the restarted relay republished, it has twice)
        assert recorded == set(ground.seen)
    finally:
        landed.set()
        for s in sessions:
            s.close()
        for p in reversed(procs):
            p.stop()
        radio.close()

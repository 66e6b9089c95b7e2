"""The relay deployment (issue 17) on two hosts over the tbf-shaped radio: a 10-minute outage loses nothing, live first.

The namespaces and veth of netns.py, the routers of deploy/relay/ (their access control keeps the raw sample,
calibration and truth keys off the radio, which is the link over tcp; every service here is a client of its own
host's router over its Unix socket, as the deployment says), and the real pipeline: on the uav host the simulator
(MAVLink on its loopback), ingest, `rssiloc relay --role onboard` and the onboard estimator; on the gcs host
`rssiloc relay --role gcs`, the GCS estimator and the recorder, served by the GCS relay alone.

Time is compressed by SPEED: the simulator flies SPEED times faster than real time and the tbf rate is
SPEED x 57,600 bit/s (the GCS relay is told the same rate), so the outage's bytes take the same share of the link as
in real time; fixed latencies (the routers' lease and redial, a query's round trip) do not shrink, so in flight
seconds they are SPEED times longer than on a real aircraft. The outage: the uav end of the veth down for 600 flight
seconds (60 s wall at SPEED 10; the demo flight ends by itself ~100 s of flight later), as test_netns_link does.
Then: 100% of the samples at the GCS estimator (its own counter) and in the recording, without a gap and once each;
catch-up (link back -> the last missed sample at the GCS) against the physical limit (the missed batches' bytes /
the link rate); and during the catch-up the live data at most 2 s of real time behind the aircraft: the onboard
estimator's estimates crossing the radio, and the samples the GCS relay republishes (their lag above the steady
state's before the outage, split into the onboard relay's hold, the radio and the GCS relay's republication, only
the radio's part scaled by SPEED). Wall time ~90 s.
"""

from __future__ import annotations

import csv
import json
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Estimate, RssiSample
from rssiloc.schemas.validation import decode
from rssiloc.services.relay.codec import decode_batch
from rssiloc.services.relay.store import BatchStore
from rssiloc.services.runtime.bus.processes import Proc
from tests.e2e.netns import Host, TwoHosts, two_hosts
from tests.e2e.stack import DEPLOY, QUIET, Stack, start_routers, wait_for
from tests.harness import spawn

pytestmark = [pytest.mark.integration]

SPEED = 10.0  # flight seconds per wall second; the link's rate scales with it
RADIO_BPS = 57_600
LINK_BPS = RADIO_BPS * SPEED
OUTAGE_AT_S = 40.0  # flight seconds: before the first loiter ends (its calibration comes in the outage)
OUTAGE_S = 600.0  # flight seconds: 10 minutes
DURATION_S = 840.0  # at most: the demo flight ends by itself after 737 scans, ~100 s of flight after the link is back
SCENARIO = ("--scenario", "demo", "--seed", "2", "--duration", str(DURATION_S))
LIVE_LAG_S = 2.0  # real-time seconds the GCS's live data may trail the aircraft during catch-up
RELAY_DEPLOY = DEPLOY / "relay"


@dataclass
class Arrivals:
    """When each sample and each onboard estimate reached one host (monotonic), from a plain subscriber."""

    samples: dict[tuple[int, int], float] = field(default_factory=dict)  # (channel, t_ns) -> first arrival
    estimates: dict[tuple[int, str, int], float] = field(default_factory=dict)  # onboard (channel, method, n)
    radio: dict[tuple[int, int], float] = field(default_factory=dict)  # a sample's live batch off the radio
    vehicle: str = "v1"
    lock: threading.Lock = field(default_factory=threading.Lock)

    def attach(self, session: zenoh.Session, radio: bool = False) -> list[zenoh.Subscriber]:
        subs = [session.declare_subscriber(keys.rssi_all(), self._on_sample),
                session.declare_subscriber(keys.estimate_all(), self._on_estimate)]
        if radio:  # the relay's live batches as they come off the radio, before the GCS relay republishes them
            subs.append(session.declare_subscriber(keys.radio_live(self.vehicle), self._on_batch))
        return subs

    def _on_batch(self, sample: zenoh.Sample) -> None:
        batch = decode_batch(self.vehicle, sample.payload.to_bytes())
        now = time.monotonic()
        with self.lock:
            for s in batch.samples:
                self.radio.setdefault((s.channel, s.t_ns), now)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        s = decode(RssiSample, sample.payload.to_bytes())
        now = time.monotonic()
        with self.lock:
            self.samples.setdefault((s.channel, s.t_ns), now)

    def _on_estimate(self, sample: zenoh.Sample) -> None:
        e = decode(Estimate, sample.payload.to_bytes())
        now = time.monotonic()
        if e.site == "onboard":
            with self.lock:
                self.estimates.setdefault((e.channel, e.method, e.n_samples), now)

    def copy(self) -> tuple[dict[tuple[int, int], float], dict[tuple[int, str, int], float]]:
        with self.lock:
            return dict(self.samples), dict(self.estimates)

    def copy_radio(self) -> dict[tuple[int, int], float]:
        with self.lock:
            return dict(self.radio)


@dataclass
class RelayFlight:
    """What the flight left: expected readings, both hosts' arrivals, the two stores' contents, timings."""

    csv_rows: list[dict[str, str]] = field(default_factory=list)
    vehicle: str = ""
    gcs_estimator_samples: int = 0
    mcap_samples: list[RssiSample] = field(default_factory=list)
    uav_samples: dict[tuple[int, int], float] = field(default_factory=dict)
    gcs_samples: dict[tuple[int, int], float] = field(default_factory=dict)
    gcs_radio: dict[tuple[int, int], float] = field(default_factory=dict)  # live batches' arrival at the GCS
    uav_radio: dict[tuple[int, int], float] = field(default_factory=dict)  # ... and on the aircraft's bus
    uav_estimates: dict[tuple[int, str, int], float] = field(default_factory=dict)
    gcs_estimates: dict[tuple[int, str, int], float] = field(default_factory=dict)
    onboard_batches: dict[int, bytes] = field(default_factory=dict)
    link_down_at: float = 0.0
    link_up_at: float = 0.0
    tc: dict[str, dict[str, int]] = field(default_factory=dict)
    wall_s: float = 0.0


def start(stack: Stack, host: Host, name: str, module: str, *args: str) -> Proc:
    """A service as a client of its own host's router over the Unix socket (the relay deployment: tcp is the radio,
    whose access control would deny a local service's raw samples)."""
    proc = stack.hosts.spawn(host, name, [module, *args, "--mode", "client", "--connect", host.sock_endpoint,
                                          *QUIET, "--instance", name])
    stack.services[name] = proc
    return proc


def fly(hosts: TwoHosts, work: Path) -> RelayFlight:
    res = RelayFlight()
    began = time.monotonic()
    prep = spawn("truth", ["rssiloc.services.simulator", *SCENARIO, "--truth", str(work / "truth.json"),
                           "--csv", str(work / "flight.csv"), "--truth-only"], work / "logs")
    assert prep.wait(60) == 0, prep.log()
    truth = json.loads((work / "truth.json").read_text())
    with open(work / "flight.csv", newline="") as f:
        res.csv_rows = list(csv.DictReader(f))
    res.vehicle = f"v{truth['vehicle_sysid']}"
    b = truth["beacon"]
    beacon = f"{b['channel']},{b['lat']},{b['lon']},{b.get('height_m', 0.0)}"
    est_args = ("--method", "svd", "--beacon", beacon, "--every", "10")  # an estimate a second of wall time
    # a history chunk is a second of the link in real time: compressed with the flight, as the link's rate is
    relay_args = ("--vehicle", res.vehicle, "--link-bps", str(LINK_BPS), "--chunk-s", str(1.0 / SPEED),
                  "--status-period-s", "0.5")
    t0 = int(truth["t0_ns"])

    stack = start_routers(hosts, RELAY_DEPLOY / "uav-router.json5", RELAY_DEPLOY / "gcs-router.json5")
    uav_seen, gcs_seen = Arrivals(vehicle=res.vehicle), Arrivals(vehicle=res.vehicle)
    subs = uav_seen.attach(stack.uav_obs.session, radio=True) + gcs_seen.attach(stack.gcs_obs.session, radio=True)
    try:
        stack.uav_obs.count_samples(recover=False)  # the flight's progress, on the aircraft's own bus
        stack.gcs_obs.collect_status("estimator")  # the GCS estimator's own count of the samples it received
        uav, gcs = hosts.uav, hosts.gcs
        rec = start(stack, gcs, "recorder", "rssiloc.services.recorder", "--out", str(work / "flight.mcap"))
        est_gcs = start(stack, gcs, "estimator-gcs", "rssiloc.services.estimator", "--site", "gcs", *est_args)
        start(stack, gcs, "relay-gcs", "rssiloc", "relay", "--role", "gcs", "--store", str(work / "gcs-store"),
              *relay_args)
        start(stack, uav, "relay-onboard", "rssiloc", "relay", "--role", "onboard",
              "--store", str(work / "onboard-store"), *relay_args)
        start(stack, uav, "estimator-onboard", "rssiloc.services.estimator", "--site", "onboard", *est_args)
        start(stack, uav, "ingest", "rssiloc.services.ingest", "--mavlink", "udpin:127.0.0.1:14550",
              "--position-rate-hz", "1")
        watched = list(stack.services.values()) + list(stack.routers.values())
        for svc, n in (("recorder", 1), ("estimator", 2), ("relay", 2), ("ingest", 1)):
            stack.gcs_obs.watch.wait(svc, n, 60, watched)  # every token crossed the radio to the GCS
        sim = hosts.spawn(uav, "simulator", ["rssiloc.services.simulator", *SCENARIO, "--speed", str(SPEED),
                                             "--mavlink", "udpout:127.0.0.1:14550", "--no-multicast-scouting"])

        def flight_s() -> float:
            return (stack.uav_obs.newest_t_ns - t0) / 1e9

        wait_for(lambda: flight_s() >= OUTAGE_AT_S, OUTAGE_AT_S / SPEED + 60,
                 lambda: f"flight at {flight_s():.0f} s, not at the outage", [sim, *watched])
        assert len(gcs_seen.copy()[0]) > 0, "nothing crossed the radio before the outage"
        hosts.link_down()
        res.link_down_at, down_at_s = time.monotonic(), flight_s()
        # the outage: 600 s of the aircraft's own flight time (~60 s wall; longer if the simulator runs late)
        wait_for(lambda: flight_s() >= down_at_s + OUTAGE_S, OUTAGE_S / SPEED + 60,
                 lambda: f"flight at {flight_s():.0f} s during the outage", [sim, *watched])
        hosts.link_up()
        res.link_up_at = time.monotonic()

        assert sim.wait((DURATION_S - OUTAGE_AT_S - OUTAGE_S) / SPEED + 60) == 0, sim.log()
        total = len(res.csv_rows)

        def gcs_samples() -> int:
            return stack.gcs_obs.counter("estimator-gcs", "samples")

        wait_for(lambda: gcs_samples() >= total and len(gcs_seen.copy()[0]) >= total, 60,
                 lambda: f"GCS estimator has {gcs_samples()}, the GCS bus {len(gcs_seen.copy()[0])} of {total}",
                 [est_gcs, rec, *watched])
        res.gcs_estimator_samples = gcs_samples()
        res.uav_samples, res.uav_estimates = uav_seen.copy()
        res.gcs_samples, res.gcs_estimates = gcs_seen.copy()
        res.gcs_radio, res.uav_radio = gcs_seen.copy_radio(), uav_seen.copy_radio()
        res.tc = hosts.tc_stats()
        assert rec.stop() == 0, rec.log()
    finally:
        for sub in subs:
            sub.undeclare()
        stack.close()
        hosts.close()
    with BatchStore(work / "onboard-store") as store:
        res.onboard_batches = {seq: store.get(seq) or b"" for seq in store.seqs()}
    with open(work / "flight.mcap", "rb") as stream:
        for _schema, channel, message in make_reader(stream).iter_messages():
            if "/rssi/" in channel.topic:
                res.mcap_samples.append(decode(RssiSample, message.data))
    res.wall_s = time.monotonic() - began
    return res


@pytest.fixture(scope="module")
def relay_flight(tmp_path_factory: pytest.TempPathFactory) -> RelayFlight:
    work = tmp_path_factory.mktemp("netns-relay")
    with two_hosts(work, rate=f"{int(LINK_BPS)}bit") as hosts:
        return fly(hosts, work)


@dataclass
class CatchUp:
    link_back_at: float  # the first sample to reach the GCS after the link came up (the routers had redialled)
    caught_up_at: float  # the last missed sample's arrival at the GCS
    history_bytes: int  # the missed batches' payload bytes: what had to cross
    history_batches: int
    history_samples: set[tuple[int, int]]  # (channel, t_ns) of the missed batches' samples

    @property
    def seconds(self) -> float:
        return self.caught_up_at - self.link_back_at

    @property
    def physical_s(self) -> float:
        return self.history_bytes * 8 / LINK_BPS


def catch_up(f: RelayFlight) -> CatchUp:
    """Which onboard batches the GCS got from the history (first arrival after the link came back, though older
    than the first batch to arrive live then), and when."""
    arrival: dict[int, float] = {}  # seq -> its samples' first arrival at the GCS
    for seq, payload in f.onboard_batches.items():
        times = [f.gcs_samples[(s.channel, s.t_ns)] for s in decode_batch(f.vehicle, payload).samples
                 if (s.channel, s.t_ns) in f.gcs_samples]
        if times:
            arrival[seq] = min(times)
    link_back_at = min(t for t in arrival.values() if t >= f.link_up_at)
    first_live = min(seq for seq, t in arrival.items() if t == link_back_at)
    missed = [seq for seq, t in arrival.items() if t >= f.link_up_at and seq < first_live]
    if not missed:  # the first batch back was history: live batches are those sent after the link came up
        missed = [seq for seq, t in arrival.items() if t > link_back_at]
    return CatchUp(link_back_at, max(arrival[s] for s in missed),
                   sum(len(f.onboard_batches[s]) for s in missed), len(missed),
                   {(x.channel, x.t_ns) for s in missed for x in decode_batch(f.vehicle, f.onboard_batches[s]).samples})


def expected(f: RelayFlight) -> set[tuple[int, int]]:
    return {(int(r["channel"]), round(float(r["time_s"]) * 1e6)) for r in f.csv_rows}


@pytest.mark.timeout(300)
def test_relay_outage_every_sample_at_the_gcs_estimator_and_recorder(relay_flight: RelayFlight) -> None:
    f = relay_flight
    total = len(f.csv_rows)
    assert f.gcs_estimator_samples == total  # 100% at the GCS estimator, once each
    assert {(ch, t // 1000) for ch, t in f.gcs_samples} == expected(f)  # and on the GCS bus (the relay's copy)
    assert f.tc["uav"]["bytes"] > 0 and f.tc["gcs"]["bytes"] > 0  # it all went through the shaped veth
    print(f"\nnetns relay: {total} samples, wall {f.wall_s:.0f} s, tc {f.tc}")


@pytest.mark.timeout(300)
def test_relay_outage_recording_has_no_gap(relay_flight: RelayFlight) -> None:
    f = relay_flight
    recorded = Counter((s.channel, s.t_ns // 1000) for s in f.mcap_samples)
    assert set(recorded) == expected(f)  # no gap: every reading is recorded
    assert set(recorded.values()) == {1}  # ... once
    assert {s.vehicle for s in f.mcap_samples} == {f.vehicle}


@pytest.mark.timeout(300)
def test_relay_outage_catch_up_near_the_physical_limit(relay_flight: RelayFlight) -> None:
    c = catch_up(relay_flight)
    f = relay_flight
    outage = {k for k, t in f.uav_samples.items() if f.link_down_at <= t <= f.link_up_at}
    print(f"\nnetns relay catch-up: {len(c.history_samples)} samples ({len(outage)} read in the outage) in "
          f"{c.history_batches} batches, {c.history_bytes} B; physical limit {c.physical_s:.2f} s wall "
          f"({c.physical_s * SPEED:.1f} s at 57,600 bit/s), "
          f"catch-up {c.seconds:.2f} s wall ({c.seconds / c.physical_s:.1f}x); "
          f"redial {c.link_back_at - relay_flight.link_up_at:.1f} s wall")
    # every sample read onboard during the outage (10 minutes of flight: a scan a second, 2 channels) came as
    # history, with those of the routers' redial after it
    assert len(outage) >= 2 * (OUTAGE_S - 2) and outage <= c.history_samples
    # one history chunk (2 s of the history's share of the link) holds this whole outage: beyond its transfer, the
    # catch-up is the chunk query's round trip over the 300 ms tbf queue and the republication, fixed latencies
    # that compressing time does not shrink
    assert c.seconds <= 2 * c.physical_s + 1.0


@pytest.mark.timeout(300)
def test_relay_live_data_leads_during_catch_up(relay_flight: RelayFlight) -> None:
    """Live first: during the catch-up the onboard estimates and the live samples reach the GCS at most 2 s of real
    time behind the aircraft.

    A live sample's lag has three parts, measured apart because they scale differently: onboard (the sample on the
    aircraft's bus -> its live batch there: the onboard relay's batch hold of 0-0.2 s and its CPU, the same wall
    time at any SPEED), the radio (the batch on the aircraft's bus -> at the GCS router: bytes on a link SPEED times
    faster, so x SPEED in real time) and the GCS relay's republication (batch -> the sample on the GCS bus: CPU, as
    is). The catch-up's cost in real time: each part's worst during the catch-up above its worst in the steady
    state before the outage, the radio's x SPEED."""
    f = relay_flight
    c = catch_up(f)
    window = (c.link_back_at, max(c.caught_up_at, c.link_back_at + 5.0))  # the catch-up, at least 5 s of wall time
    live = [k for k, t in f.gcs_samples.items() if k in f.gcs_radio and k in f.uav_radio and k in f.uav_samples]

    def worst(keys_: list[tuple[int, int]]) -> tuple[float, float, float, int]:
        return (max(f.uav_radio[k] - f.uav_samples[k] for k in keys_),
                max(f.gcs_radio[k] - f.uav_radio[k] for k in keys_),
                max(f.gcs_samples[k] - f.gcs_radio[k] for k in keys_), len(keys_))

    steady = worst([k for k in live if f.gcs_samples[k] < f.link_down_at])
    during = worst([k for k in live if window[0] <= f.gcs_samples[k] <= window[1]
                    and f.uav_samples[k] >= c.link_back_at])  # sent once the link was back: live, not history
    excess = [max(0.0, d - s) for d, s in zip(during[:3], steady[:3], strict=True)]
    extra_s = excess[0] + excess[1] * SPEED + excess[2]
    lag_estimates = [(t - f.uav_estimates[k]) * SPEED for k, t in f.gcs_estimates.items()
                     if window[0] <= t <= window[1] and k in f.uav_estimates]
    print(f"\nnetns relay live lag (wall s, worst onboard + radio + republish): steady {steady[0]:.3f} + "
          f"{steady[1]:.3f} + {steady[2]:.3f} (n={steady[3]}); during catch-up {during[0]:.3f} + {during[1]:.3f} + "
          f"{during[2]:.3f} (n={during[3]}): "
          f"{extra_s:.2f} s real time above the steady state; onboard estimates at the GCS during catch-up max "
          f"{max(lag_estimates):.2f} s real time (n={len(lag_estimates)})")
    assert steady[3] >= 20 and during[3] >= 20 and len(lag_estimates) >= 3
    assert extra_s <= LIVE_LAG_S
    assert max(lag_estimates) <= LIVE_LAG_S

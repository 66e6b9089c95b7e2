"""Onboard and ground station as two hosts over a 57600 bit/s radio link: outage and restart lose nothing.

One flight of the `demo` scenario (seed 2, real time) per router implementation (`rssiloc router`, and zenohd
with the same configs when it is on PATH) through the deployment of deploy/README.md in two network
namespaces (tests/e2e/netns.py). During the flight, in this order:
1. restart: once the GCS estimator has published (its first estimate comes with the calibration, at the 200-sample
   iteration: ~200 s of flight), it is SIGKILLed and started again; it recovers the history from ingest's
   AdvancedPublisher cache over the radio, and each estimate it then publishes equals the onboard (uninterrupted)
   estimator's estimate of the same iteration within 1 m;
2. outage: once the restarted estimator has caught up (it has received every sample flown before its restart), the
   radio link is down for 30 s, then up; the routers redial, the AdvancedSubscribers at the GCS recover the missed
   samples from the caches.
After the flight, the GCS has 100% of the samples the simulated sensor produced, the recording has no gap, and the
GCS's final estimate equals the onboard one within 1 m.

The order matters, and is waited for by data. Until 2026-12-24 the outage began at a fixed 190 s of flight, which
came before the restart (~200 s): the link went down a few seconds after the new estimator started, while its
history crossed the radio, and in 1 fresh-clone run of 5 the restarted estimator kept 28 of 500 samples. That is a
limit of zenoh-ext's AdvancedSubscriber, not of this deployment: a publisher it meets late (here: back after the
outage, before anything of it arrived) has its live samples delivered before its cached ones, and the cached ones
are then dropped with no miss reported (docs/ARCHITECTURE.md, zenoh_bus.py's note).

Sizing: the flight produces 2 samples/s on 2 channel keys plus 1 position/s; ingest's cache (3600 per key) holds
the whole flight, so it covers both the 30 s outage (30 samples per key) and the restart's full history (~200 per
key). The binding limit is zenoh-ext's fixed 10 s timeout on a history query: the restart's history (~70 kB of
JSON, compressed on the link) must cross the 57600 bit/s radio within it while the live stream goes on. It flew at
2x until every sample carried the attitude (+30% bytes): at 2x the live stream then left too little of the radio,
one key's history query timed out, and that key's samples never reached the restarted estimator. Real time is what
an aircraft flies.
"""

from __future__ import annotations

import csv
import json
import signal
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest
from mcap.reader import make_reader

from rssiloc.schemas.messages import Estimate, RssiSample
from rssiloc.schemas.validation import decode
from rssiloc.services.runtime.geo.frame import geodesic_distance_m
from tests.e2e.netns import TwoHosts, two_hosts
from tests.e2e.stack import DEPLOY, ROUTERS, Stack, start_routers, wait_for
from tests.harness import spawn

pytestmark = [pytest.mark.integration]

SPEED = 1.0
OUTAGE_S = 30.0
RESTART_AT_S = 165.0  # flight seconds, at least: after the first loiter (ends at 153 s), once the GCS has estimated
FIRST_ESTIMATE_S = 205.0  # flight seconds by which the GCS's first estimate (the 200-sample iteration) is out
CATCH_UP_S = 90.0  # wall seconds the restarted estimator may take to receive, over the radio, what was flown before it
# flight seconds the flight must last: the restart, the slowest catch-up waited for, the outage, and 10 s of link
# before the landing (CI's slower machine caught up at 232 s, which the 270 s flight of before left no room for; the
# recovery of what the outage missed may go on after the flight, as on a landing)
FLIGHT_NEEDED_S = FIRST_ESTIMATE_S + CATCH_UP_S * SPEED + OUTAGE_S * SPEED + 10.0
DURATION_S = 420.0  # asked for: the pilot turns home when the landing just fits (seed 2 lands at 351 s; 310 -> 270 s)
SCENARIO = ("--scenario", "demo", "--seed", "2", "--duration", str(DURATION_S))
METHODS = "svd,paper"
MATCH_M = 1.0


def estimator_args(site: str, beacon: str) -> list[str]:
    return ["--site", site, "--method", METHODS, "--beacon", beacon]


def key_of(e: Estimate) -> tuple[int, str, int]:
    return (e.channel, e.method, e.n_samples)


def distance_m(a: Estimate, b: Estimate) -> float:
    return float(geodesic_distance_m(a.lat, a.lon, b.lat, b.lon))


class Flight:
    """What the flight left: the simulator's CSV, the observers' views, timings, the MCAP, tc statistics."""

    def __init__(self, work: Path) -> None:
        self.work = work
        self.csv_rows: list[dict[str, str]] = []
        self.truth: dict = {}
        self.restart_at = 0.0
        self.drain_s = 0.0
        self.tc: dict[str, dict[str, int]] = {}
        self.onboard: list[Estimate] = []
        self.gcs_all: list[Estimate] = []
        self.gcs_after_restart: list[Estimate] = []
        self.gcs_total = 0
        self.live_counts: dict[tuple[str, int], int] = {}
        self.mcap_samples: list[RssiSample] = []
        self.gcs_log = ""


def fly(hosts: TwoHosts, work: Path, router: str = "rssiloc") -> Flight:
    res = Flight(work)
    prep = spawn("truth", ["rssiloc.services.simulator", *SCENARIO, "--truth", str(work / "truth.json"),
                           "--csv", str(work / "flight.csv"), "--truth-only"], work / "logs")
    assert prep.wait(60) == 0, prep.log()
    res.truth = json.loads((work / "truth.json").read_text())
    with open(work / "flight.csv", newline="") as f:
        res.csv_rows = list(csv.DictReader(f))
    b = res.truth["beacon"]
    beacon = f"{b['channel']},{b['lat']},{b['lon']},{b.get('height_m', 0.0)}"
    t0 = int(res.truth["t0_ns"])
    flight_end_s = float(res.csv_rows[-1]["time_s"]) - t0 / 1e9  # the last reading, on landing
    assert flight_end_s >= FLIGHT_NEEDED_S, f"the flight lands at {flight_end_s:.0f} s: no room for the outage"

    stack: Stack = start_routers(hosts, DEPLOY / "uav-router.json5", DEPLOY / "gcs-router.json5", impl=router)
    try:
        stack.uav_obs.collect_estimates()
        stack.gcs_obs.collect_estimates()
        stack.uav_obs.count_samples(recover=False)  # onboard: the flight's progress, on the aircraft's own bus
        stack.gcs_obs.count_samples(recover=False)  # what crossed the radio live (the gaps stay gaps here)
        stack.gcs_obs.collect_status("estimator")  # the GCS estimator's own count of the samples it received
        uav, gcs = hosts.uav, hosts.gcs
        rec = stack.start(gcs, "recorder", "rssiloc.services.recorder", "--out", str(work / "flight.mcap"))
        est_gcs = stack.start(gcs, "estimator-gcs", "rssiloc.services.estimator", *estimator_args("gcs", beacon))
        stack.start(uav, "estimator-onboard", "rssiloc.services.estimator", *estimator_args("onboard", beacon))
        stack.start(uav, "ingest", "rssiloc.services.ingest", "--mavlink", "udpin:127.0.0.1:14550",
                    "--position-rate-hz", "1")
        watched = list(stack.services.values()) + list(stack.routers.values())
        for svc, n in (("recorder", 1), ("estimator", 2), ("ingest", 1)):
            stack.gcs_obs.watch.wait(svc, n, 60, watched)  # every token crossed the radio to the GCS
        sim = hosts.spawn(uav, "simulator", ["rssiloc.services.simulator", *SCENARIO, "--speed", str(SPEED),
                                             "--mavlink", "udpout:127.0.0.1:14550", "--no-multicast-scouting"])

        def flight_s() -> float:
            return (stack.uav_obs.newest_t_ns - t0) / 1e9

        # 1. restart: SIGKILL the GCS estimator once it has published, and start it again
        wait_for(lambda: flight_s() >= RESTART_AT_S and bool(stack.gcs_obs.estimates_of("gcs")),
                 RESTART_AT_S / SPEED + 60, lambda: f"no GCS estimate by {flight_s():.0f} s of flight", [sim, est_gcs])
        est_gcs.signal(signal.SIGKILL)
        est_gcs.wait(10)
        res.gcs_log = est_gcs.log()
        res.restart_at = time.monotonic()
        est_gcs2 = stack.start(gcs, "estimator-gcs-2", "rssiloc.services.estimator", *estimator_args("gcs", beacon))

        # 2. outage: once the restarted estimator has every sample flown before its restart, the link down for
        # OUTAGE_S (its status, every few seconds, says how many it has)
        with stack.uav_obs.lock:
            before_restart = sum(len(v) for v in stack.uav_obs.samples.values())
        wait_for(lambda: stack.gcs_obs.counter("estimator-gcs-2", "samples") >= before_restart, CATCH_UP_S,
                 lambda: f"the restarted GCS estimator has {stack.gcs_obs.counter('estimator-gcs-2', 'samples')} of "
                         f"the {before_restart} samples flown before its restart", [sim, est_gcs2])
        assert flight_s() + OUTAGE_S * SPEED <= flight_end_s - 10, flight_s()  # the link is back before the end
        hosts.link_down()
        t_down = time.monotonic()
        time.sleep(OUTAGE_S)  # the outage itself: wall time during which the radio carries nothing
        hosts.link_up()

        assert sim.wait(DURATION_S / SPEED + 60) == 0, sim.log()
        expected = Counter((f"v{res.truth['vehicle_sysid']}", int(r["channel"])) for r in res.csv_rows)
        total = sum(expected.values())

        def gcs_samples() -> int:
            return stack.gcs_obs.counter("estimator-gcs-2", "samples")

        wait_for(lambda: gcs_samples() >= total, 120, lambda: f"GCS estimator has {gcs_samples()} of {total} samples",
                 [est_gcs2, rec])
        res.drain_s = time.monotonic() - t_down - OUTAGE_S
        res.gcs_total = gcs_samples()
        res.live_counts = stack.gcs_obs.counts()

        # the estimators' last iterations: every complete block of EVERY samples of each target channel
        targets = {t["channel"] for t in res.truth["transmitters"]}
        final_n = {ch: (expected[(f"v{res.truth['vehicle_sysid']}", ch)] // 50) * 50 for ch in targets}

        def finals(site: str) -> set[tuple[int, str]]:
            obs = stack.gcs_obs if site == "gcs" else stack.uav_obs  # each site's estimates, seen on its own host
            return {(e.channel, e.method) for e in obs.estimates_of(site)
                    if e.n_samples == final_n[e.channel]}

        want = {(ch, m) for ch in targets for m in METHODS.split(",")}
        wait_for(lambda: finals("gcs") >= want and finals("onboard") >= want, 120,
                 lambda: f"final estimates missing: gcs {finals('gcs')} onboard {finals('onboard')} of {want}",
                 [est_gcs2])
        res.onboard = stack.uav_obs.estimates_of("onboard")
        res.gcs_all = stack.gcs_obs.estimates_of("gcs")
        res.gcs_after_restart = stack.gcs_obs.estimates_of("gcs", since=res.restart_at)
        res.tc = hosts.tc_stats()
        assert rec.stop() == 0, rec.log()
    finally:
        stack.close()
        hosts.close()
    with open(work / "flight.mcap", "rb") as stream:
        for _schema, channel, message in make_reader(stream).iter_messages():
            if "/rssi/" in channel.topic:
                res.mcap_samples.append(decode(RssiSample, message.data))
    return res


@pytest.fixture(scope="module", params=ROUTERS)
def flight(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Flight]:
    """One flight per router implementation (ours, and zenohd when it is on PATH): the same checks pass with either."""
    work = tmp_path_factory.mktemp(f"netns-flight-{request.param}")
    with two_hosts(work) as hosts:
        result = fly(hosts, work, request.param)
    print(f"\nnetns flight ({request.param}): tc {result.tc}, GCS complete {result.drain_s:.1f} s after the link "
          f"came back, live {result.live_counts}")
    yield result


@pytest.mark.timeout(720)
def test_outage_gcs_has_every_sample(flight: Flight) -> None:
    expected = Counter((f"v{flight.truth['vehicle_sysid']}", int(r["channel"])) for r in flight.csv_rows)
    # 100% at the GCS estimator's AdvancedSubscriber (history after its restart + recovery after the outage), once
    assert flight.gcs_total == sum(expected.values())
    assert sum(flight.live_counts.values()) < flight.gcs_total  # the outage did cost the live stream samples
    assert flight.tc["uav"]["bytes"] > 0 and flight.tc["gcs"]["bytes"] > 0  # it all went through the shaped veth


@pytest.mark.timeout(720)
def test_outage_recording_has_no_gap(flight: Flight) -> None:
    expected = Counter((f"v{flight.truth['vehicle_sysid']}", int(r["channel"])) for r in flight.csv_rows)
    recorded = Counter((s.vehicle, s.channel) for s in flight.mcap_samples)
    times = {(int(r["channel"]), round(float(r["time_s"]) * 1e6)) for r in flight.csv_rows}
    assert {(s.channel, s.t_ns // 1000) for s in flight.mcap_samples} == times  # no gap: every reading is recorded
    assert recorded == expected  # ... once


@pytest.mark.timeout(720)
def test_outage_gcs_final_estimate_equals_onboard(flight: Flight) -> None:
    onboard = {key_of(e): e for e in flight.onboard}
    finals: dict[tuple[int, str], Estimate] = {}
    for e in flight.gcs_all:
        k = key_of(e)
        if finals.get((e.channel, e.method)) is None or k[2] >= finals[(e.channel, e.method)].n_samples:
            finals[(e.channel, e.method)] = e
    assert finals
    for (ch, method), e in finals.items():
        ref = onboard[key_of(e)]
        assert distance_m(e, ref) < MATCH_M, (ch, method, e, ref)


@pytest.mark.timeout(720)
def test_restarted_gcs_estimator_recovers_the_history(flight: Flight) -> None:
    assert "ready" in flight.gcs_log  # the first one ran before its SIGKILL
    onboard = {key_of(e): e for e in flight.onboard}
    after = flight.gcs_after_restart
    assert after, "the restarted estimator published nothing"
    first = min(e.n_samples for e in after)
    assert first <= 200  # it replayed from the start of the flight (history), not from the restart on
    # the onboard estimator got its calibration at the loiter's end and so published only from that iteration on;
    # the restarted one had the calibration first (history) and published every iteration: compare the common ones
    common = [e for e in after if key_of(e) in onboard]
    assert len(common) >= 4, (sorted(map(key_of, after)), sorted(onboard))
    for e in common:
        assert distance_m(e, onboard[key_of(e)]) < MATCH_M, (e, onboard[key_of(e)])

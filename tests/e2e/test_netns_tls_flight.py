"""A whole flight over the mutual-TLS radio link, and two vehicles each held to their own keys (issue 17).

The namespaces and tbf-shaped veth of netns.py, the routers of deploy/tls/: the aircraft's rendered from
uav-router.json5.template with v1's certificate, the ground station's rendered by `rssiloc fleet-config` for the
fleet v1,v2 from gcs-router.json5.template (the one-vehicle rules, copied per vehicle). Certificates from
tests/e2e/tls.py. The second vehicle v2 sits in the third namespace of test_netns_tls (its own veth to the gcs
host) with its own certificate.

1. Flight: the simulator, ingest and the onboard estimator fly the `demo` scenario (seed 2, 330 s of flight) on the
   uav host, time compressed by SPEED (the simulator's --speed, the tbf rate SPEED x 57,600 bit/s); the GCS
   estimator and the recorder on the gcs host get every sample (the estimator's own counter; the recording has
   every reading once), and the GCS's final estimate of each method equals the onboard one within 1 m.
2. Fleet: v2's session puts under rssiloc/v2/** and reaches the GCS; its put under rssiloc/v1/** does not; v1's put
   under rssiloc/v2/** does not either, while its own does.
Wall time ~60 s.
"""

from __future__ import annotations

import csv
import json
import subprocess
import threading
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader

from rssiloc.schemas.messages import Estimate, RssiSample
from rssiloc.schemas.validation import decode
from rssiloc.services.runtime.geo.frame import geodesic_distance_m
from tests.e2e.netns import Host, TwoHosts, two_hosts
from tests.e2e.stack import QUIET, Observer, Stack, wait_for
from tests.e2e.test_netns_tls import stranger_host, tls_endpoint
from tests.e2e.tls import PROBE_REFUSED, TEMPLATES, Pki, make_pki, render
from tests.harness import spawn

pytestmark = [pytest.mark.integration]

SPEED = 10.0
LINK_BPS = 57_600 * SPEED
SCENARIO = ("--scenario", "demo", "--seed", "2", "--duration", "330")
FLEET = ("v1", "v2")
METHODS = "svd,paper"
EVERY = 50
MATCH_M = 1.0


def fleet_gcs_config(work: Path, hosts: TwoHosts, pki: Pki) -> Path:
    """The ground router's config for the whole fleet, rendered by the product's own command."""
    out = work / "gcs-fleet-router.json5"
    values = {"GCS_ADDRESS": hosts.gcs.addr, "CA": pki.ca.cert, "KEY": pki.gcs.key, "CERT": pki.gcs.cert}
    proc = spawn("fleet-config", ["rssiloc", "fleet-config", "--template", str(TEMPLATES / "gcs-router.json5.template"),
                                  "--vehicles", ",".join(FLEET), "--out", str(out),
                                  *(a for k, v in values.items() for a in ("--set", f"{k}={v}"))], work / "logs")
    assert proc.wait(60) == 0, proc.log()
    return out


def start_fleet_routers(hosts: TwoHosts, pki: Pki, work: Path) -> Stack:
    """v1's aircraft router (deploy/tls template) and the fleet's ground router; an observer on each side."""
    gcs_conf = fleet_gcs_config(work, hosts, pki)
    ident = pki.vehicles["v1"]
    uav_conf = render("uav-router.json5.template", work / "uav-router.json5", GCS_ADDRESS=hosts.gcs.addr,
                      CA=pki.ca.cert, KEY=ident.key, CERT=ident.cert)
    routers = {
        "gcs": hosts.spawn(hosts.gcs, "router-gcs", [
            "rssiloc.services.runtime.bus.router", "--instance", "gcs", "--config", str(gcs_conf), *QUIET,
            "--listen", Host.local_endpoint, "--listen", hosts.gcs.sock_endpoint, "--listen", tls_endpoint(hosts.gcs)]),
        "uav": hosts.spawn(hosts.uav, "router-uav", [
            "rssiloc.services.runtime.bus.router", "--instance", "uav", "--config", str(uav_conf), *QUIET,
            "--listen", Host.local_endpoint, "--listen", hosts.uav.sock_endpoint]),
    }
    for role, host in (("gcs", hosts.gcs), ("uav", hosts.uav)):
        wait_for(host.sock.exists, 20, f"router-{role} did not listen on {host.sock}", list(routers.values()))
    stack = Stack(hosts, routers, Observer.open(hosts.uav), Observer.open(hosts.gcs))
    stack.gcs_obs.watch.wait("router", 2, 40, list(routers.values()))  # the TLS link is up and carries the routing
    stack.uav_obs.watch.wait("router", 2, 40, list(routers.values()))
    return stack


@dataclass
class TlsFlight:
    csv_rows: list[dict[str, str]] = field(default_factory=list)
    truth: dict = field(default_factory=dict)
    gcs_estimator_samples: int = 0
    onboard: list[Estimate] = field(default_factory=list)
    gcs: list[Estimate] = field(default_factory=list)
    mcap_samples: list[RssiSample] = field(default_factory=list)
    probes: dict[str, int] = field(default_factory=dict)  # probe -> exit code
    probe_logs: str = ""
    received: list[str] = field(default_factory=list)  # probe keys that reached the GCS, in order
    tc: dict[str, dict[str, int]] = field(default_factory=dict)


def fly(hosts: TwoHosts, work: Path) -> TlsFlight:
    res = TlsFlight()
    prep = spawn("truth", ["rssiloc.services.simulator", *SCENARIO, "--truth", str(work / "truth.json"),
                           "--csv", str(work / "flight.csv"), "--truth-only"], work / "logs")
    assert prep.wait(60) == 0, prep.log()
    res.truth = json.loads((work / "truth.json").read_text())
    with open(work / "flight.csv", newline="") as f:
        res.csv_rows = list(csv.DictReader(f))
    vehicle = f"v{res.truth['vehicle_sysid']}"
    assert vehicle == "v1", vehicle  # the certificate the aircraft's router presents
    b = res.truth["beacon"]
    est = ("--method", METHODS, "--beacon", f"{b['channel']},{b['lat']},{b['lon']},{b.get('height_m', 0.0)}")
    pki = make_pki(work / "pki", f"IP:{hosts.gcs.addr}", FLEET)
    stack = start_fleet_routers(hosts, pki, work)
    lock = threading.Lock()

    def on_probe(sample: zenoh.Sample) -> None:
        with lock:
            res.received.append(str(sample.key_expr))

    probe_sub = stack.gcs_obs.session.declare_subscriber("rssiloc/*/probe/*", on_probe)
    try:
        with stranger_host(hosts) as v2_host:
            stack.uav_obs.collect_estimates()
            stack.gcs_obs.collect_estimates()
            stack.gcs_obs.collect_status("estimator")
            uav, gcs = hosts.uav, hosts.gcs
            rec = stack.start(gcs, "recorder", "rssiloc.services.recorder", "--out", str(work / "flight.mcap"))
            est_gcs = stack.start(gcs, "estimator-gcs", "rssiloc.services.estimator", "--site", "gcs", *est)
            stack.start(uav, "estimator-onboard", "rssiloc.services.estimator", "--site", "onboard", *est)
            stack.start(uav, "ingest", "rssiloc.services.ingest", "--mavlink", "udpin:127.0.0.1:14550",
                        "--position-rate-hz", "1")
            watched = list(stack.services.values()) + list(stack.routers.values())
            for svc, n in (("recorder", 1), ("estimator", 2), ("ingest", 1)):
                stack.gcs_obs.watch.wait(svc, n, 60, watched)  # every token crossed the TLS link to the GCS
            sim = hosts.spawn(uav, "simulator", ["rssiloc.services.simulator", *SCENARIO, "--speed", str(SPEED),
                                                 "--mavlink", "udpout:127.0.0.1:14550", "--no-multicast-scouting"])

            # 2. during the flight: each vehicle's session, its own key and the other's; the other's first, so that
            # once the own key has arrived the other's would have too (each probe routes its put before it exits)
            def probe(name: str, host: Host, key: str, who: str) -> int:
                ident = pki.vehicles[who]
                proc = hosts.spawn(host, name, ["tests.e2e.tls", tls_endpoint(hosts.gcs), key, "--timeout-ms", "8000",
                                                "--ca", str(pki.ca.cert), "--cert", str(ident.cert),
                                                "--key-file", str(ident.key)])
                try:
                    code = proc.wait(60)
                except subprocess.TimeoutExpired:
                    code = -1
                res.probe_logs += f"--- {name}: {proc.log()[-600:]}\n"
                return code

            for name, host, key, who in (("v2-as-v1", v2_host, "rssiloc/v1/probe/from-v2", "v2"),
                                         ("v2-own", v2_host, "rssiloc/v2/probe/from-v2", "v2"),
                                         ("v1-as-v2", uav, "rssiloc/v2/probe/from-v1", "v1"),
                                         ("v1-own", uav, "rssiloc/v1/probe/from-v1", "v1")):
                res.probes[name] = probe(name, host, key, who)
            wait_for(lambda: {"rssiloc/v2/probe/from-v2", "rssiloc/v1/probe/from-v1"} <= set(res.received), 20,
                     lambda: f"own probes at the GCS: {res.received}\n{res.probe_logs}")

            # 1. the flight to its end: every sample at the GCS estimator, the final estimates on both sides
            assert sim.wait(400 / SPEED + 60) == 0, sim.log()
            expected = Counter(int(r["channel"]) for r in res.csv_rows)
            total = sum(expected.values())

            def gcs_samples() -> int:
                return stack.gcs_obs.counter("estimator-gcs", "samples")

            wait_for(lambda: gcs_samples() >= total, 60, lambda: f"GCS estimator has {gcs_samples()} of {total}",
                     [est_gcs, rec, *watched])
            res.gcs_estimator_samples = gcs_samples()
            targets = {t["channel"] for t in res.truth["transmitters"]}
            final_n = {ch: (expected[ch] // EVERY) * EVERY for ch in targets}

            def finals(obs: Observer, site: str) -> set[tuple[int, str]]:
                return {(e.channel, e.method) for e in obs.estimates_of(site) if e.n_samples == final_n[e.channel]}

            want = {(ch, m) for ch in targets for m in METHODS.split(",")}
            wait_for(lambda: finals(stack.gcs_obs, "gcs") >= want and finals(stack.uav_obs, "onboard") >= want, 60,
                     lambda: f"final estimates: gcs {finals(stack.gcs_obs, 'gcs')} onboard "
                             f"{finals(stack.uav_obs, 'onboard')} of {want}", [est_gcs])
            res.onboard, res.gcs = stack.uav_obs.estimates_of("onboard"), stack.gcs_obs.estimates_of("gcs")
            res.tc = hosts.tc_stats()
            assert rec.stop() == 0, rec.log()
    finally:
        probe_sub.undeclare()
        stack.close()
        hosts.close()
    with open(work / "flight.mcap", "rb") as stream:
        for _schema, channel, message in make_reader(stream).iter_messages():
            if "/rssi/" in channel.topic:
                res.mcap_samples.append(decode(RssiSample, message.data))
    return res


@pytest.fixture(scope="module")
def tls_flight(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TlsFlight]:
    work = tmp_path_factory.mktemp("tls-flight")
    with two_hosts(work, rate=f"{int(LINK_BPS)}bit") as hosts:
        yield fly(hosts, work)


@pytest.mark.timeout(240)
def test_tls_flight_every_sample_at_the_gcs_estimator_and_recorder(tls_flight: TlsFlight) -> None:
    f = tls_flight
    assert f.gcs_estimator_samples == len(f.csv_rows)
    recorded = Counter((s.channel, s.t_ns // 1000) for s in f.mcap_samples)
    assert set(recorded) == {(int(r["channel"]), round(float(r["time_s"]) * 1e6)) for r in f.csv_rows}
    assert set(recorded.values()) == {1}
    assert f.tc["uav"]["bytes"] > 0 and f.tc["gcs"]["bytes"] > 0  # it went through the shaped veth


@pytest.mark.timeout(240)
def test_tls_flight_gcs_final_estimate_equals_onboard(tls_flight: TlsFlight) -> None:
    onboard = {(e.channel, e.method, e.n_samples): e for e in tls_flight.onboard}
    finals: dict[tuple[int, str], Estimate] = {}
    for e in tls_flight.gcs:
        best = finals.get((e.channel, e.method))
        if best is None or e.n_samples >= best.n_samples:
            finals[(e.channel, e.method)] = e
    assert {m for _ch, m in finals} == set(METHODS.split(","))
    for (ch, method), e in finals.items():
        ref = onboard[(ch, method, e.n_samples)]
        assert float(geodesic_distance_m(e.lat, e.lon, ref.lat, ref.lon)) < MATCH_M, (ch, method, e, ref)


@pytest.mark.timeout(240)
def test_two_vehicles_each_reach_the_gcs_with_their_own_keys_only(tls_flight: TlsFlight) -> None:
    f = tls_flight
    assert all(code == 0 for code in f.probes.values()), f"{f.probes}\n{f.probe_logs}"  # each session admitted
    assert PROBE_REFUSED not in f.probes.values()
    assert sorted(f.received) == ["rssiloc/v1/probe/from-v1", "rssiloc/v2/probe/from-v2"], (f.received,
                                                                                          f.probe_logs)

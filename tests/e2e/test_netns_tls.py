"""The radio link over mutual TLS, access control at the ground router, and a stranger refused.

Topology: the `uav` and `gcs` namespaces of netns.py (veth, tbf 57600 bit/s), plus a third namespace `rl-str-<pid>`
(the stranger) on its own unshaped veth to the gcs namespace (10.77.1.1/30 - 10.77.1.2/30), with a route to the gcs
router's radio address. Both routers run deploy/tls/*.json5.template rendered with certificates that the test makes
with openssl (tests/e2e/tls.py) in its tmp dir: a fleet CA, `gcs` (SAN IP:10.77.0.2), `v1` (CN = vehicle id).

1. mTLS: the uav router dials tls/10.77.0.2:7447 and both routers' liveliness tokens cross the link; data published
   by a client of the uav router reaches a client of the gcs router.
2. Access control (gcs router, subject = the certificate CN `v1`): puts on rssiloc/v1/** pass, puts on
   rssiloc/v2/** from the same session are dropped at the gcs router.
3. Stranger: a session with no certificate, one with a certificate of another CA (claiming CN v1), and a plain TCP
   session are all refused by the gcs router; the same probe with v1's certificate is admitted (the control that
   proves the route works and only the certificate differs).
4. What a vehicle receives (gcs router, egress): a client of the uav router subscribed to rssiloc/** and to
   rssiloc/v2/rssi/* gets v1's keys from the gcs (a command, an estimate, a cached calibration through history)
   and nothing of another vehicle v2, live or cached, nor v2's publishers' liveliness, though its subscriptions
   reached the gcs for v2's keys too.
"""

from __future__ import annotations

import contextlib
import os
import re
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import msgspec
import pytest
import zenoh

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Calibration, RssiSample
from rssiloc.schemas.validation import encode
from rssiloc.services.runtime.bus.processes import Proc
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from tests.e2e.netns import ROUTER_PORT, Host, TwoHosts, sh, two_hosts
from tests.e2e.stack import QUIET, Observer, Stack, wait_for
from tests.e2e.tls import PROBE_REFUSED, Pki, make_pki, render
from tests.harness import Waiter

pytestmark = [pytest.mark.integration]

VEHICLE = "v1"
STRANGER_ADDR, STRANGER_GW = "10.77.1.1", "10.77.1.2"  # the stranger's own /30 to the gcs namespace
STR_RE = re.compile(r"^rl-str-(\d+)$")
N_PUTS = 20


def tls_endpoint(host: Host) -> str:
    return f"tls/{host.addr}:{ROUTER_PORT}"


@dataclass
class TlsStack:
    stack: Stack
    pki: Pki
    stranger: Host


def _remove_stale_strangers() -> None:
    for line in sh("ip", "netns", "list", check=False).stdout.splitlines():
        m = STR_RE.match(line.split()[0]) if line.split() else None
        if m and not Path(f"/proc/{m.group(1)}").exists():
            sh("ip", "netns", "del", line.split()[0], check=False)


@contextlib.contextmanager
def stranger_host(hosts: TwoHosts) -> Iterator[Host]:
    """A third namespace joined to the gcs namespace by its own veth, routed to the gcs router's radio address."""
    _remove_stale_strangers()
    pid = os.getpid()
    ns, dev, gcs_dev = f"rl-str-{pid}", f"rls{pid}"[:15], f"rlx{pid}"[:15]
    sh("ip", "netns", "add", ns)
    try:
        sh("ip", "link", "add", dev, "netns", ns, "type", "veth", "peer", "name", gcs_dev, "netns", hosts.gcs.ns)
        sh("ip", "-n", ns, "addr", "add", f"{STRANGER_ADDR}/30", "dev", dev)
        sh("ip", "-n", hosts.gcs.ns, "addr", "add", f"{STRANGER_GW}/30", "dev", gcs_dev)
        for n, d in ((ns, dev), (ns, "lo"), (hosts.gcs.ns, gcs_dev)):
            sh("ip", "-n", n, "link", "set", d, "up")
        # the gcs router listens on its radio address only; the gcs host delivers it from any of its interfaces
        sh("ip", "-n", ns, "route", "add", f"{hosts.gcs.addr}/32", "via", STRANGER_GW)
        yield Host("stranger", ns, STRANGER_ADDR, dev, hosts.gcs.sock.parent / "stranger.sock")
    finally:
        sh("ip", "netns", "del", ns, check=False)


def start_tls_routers(hosts: TwoHosts, pki: Pki, work: Path) -> Stack:
    """Both routers from the deploy/tls templates; the gcs also listens on its Unix socket for the test."""
    gcs_conf = render("gcs-router.json5.template", work / "gcs-router.json5", GCS_ADDRESS=hosts.gcs.addr,
                      CA=pki.ca.cert, KEY=pki.gcs.key, CERT=pki.gcs.cert, VEHICLE=VEHICLE)
    ident = pki.vehicles[VEHICLE]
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
    # each router's own token seen from the other side: the TLS link is up and carries the routing
    stack.gcs_obs.watch.wait("router", 2, 40, list(routers.values()))
    stack.uav_obs.watch.wait("router", 2, 40, list(routers.values()))
    return stack


@pytest.fixture(scope="module")
def tls_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TlsStack]:
    work = tmp_path_factory.mktemp("tls")
    with two_hosts(work) as hosts:
        pki = make_pki(work / "pki", f"IP:{hosts.gcs.addr}")
        stack = start_tls_routers(hosts, pki, work)
        try:
            with stranger_host(hosts) as stranger:
                yield TlsStack(stack, pki, stranger)
        finally:
            stack.close()


def matching(pub: zenoh.Publisher) -> bool:
    """Whether a subscriber matches `pub`'s key."""
    return bool(pub.matching_status.matching)  # type: ignore[attr-defined]  # stubs: bool; it's a MatchingStatus


def sample(vehicle: str, i: int) -> RssiSample:
    return RssiSample(t_ns=1_700_000_000_000_000_000 + i * 1_000_000_000, vehicle=vehicle, channel=0, lat=35.7,
                      lon=-78.7, alt_m=150.0, rel_alt_m=60.0, rssi_dbm=-80.0 - i % 7)


@pytest.mark.timeout(120)
def test_mtls_link_admits_vehicle_and_acl_holds_it_to_its_own_keys(tls_stack: TlsStack) -> None:
    stack = tls_stack.stack
    stack.gcs_obs.count_samples(recover=False)
    uav = stack.uav_obs.session
    # v2's puts go first on the same link and priority as v1's: once every v1 put has arrived, so would have v2's.
    # BLOCK, as ingest publishes: the default (drop) lets the uav router drop puts when the 57600 bit/s link is busy
    block = zenoh.CongestionControl.BLOCK
    pubs = {v: uav.declare_publisher(keys.rssi(v, 0), encoding=zenoh.Encoding.APPLICATION_JSON,
                                     congestion_control=block) for v in ("v2", VEHICLE)}
    # the gcs subscriber's declaration must reach the uav side first, or its session drops the puts as unwanted
    wait_for(lambda: all(matching(p) for p in pubs.values()), 30,
             "the gcs subscriber never reached the uav side", list(stack.routers.values()))
    for i in range(N_PUTS):
        for vehicle in ("v2", VEHICLE):
            pubs[vehicle].put(encode(sample(vehicle, i)))
    wait_for(lambda: stack.gcs_obs.counts().get((VEHICLE, 0), 0) >= N_PUTS, 40,
             lambda: f"gcs saw {stack.gcs_obs.counts()} of {N_PUTS} v1 puts", list(stack.routers.values()))
    counts = stack.gcs_obs.counts()
    assert counts[(VEHICLE, 0)] == N_PUTS
    assert counts.get(("v2", 0), 0) == 0, "the gcs router let vehicle v1 publish under rssiloc/v2/**"
    # the refusal is the gcs router's: the uav side itself saw both (its own router does no access control)
    assert all(r.running() for r in stack.routers.values())


def run_probe(hosts: TwoHosts, stranger: Host, name: str, endpoint: str, key: str, *extra: str) -> Proc:
    return hosts.spawn(stranger, name, ["tests.e2e.tls", endpoint, key, "--timeout-ms", "6000", *extra])


@pytest.mark.timeout(120)
def test_stranger_without_fleet_certificate_is_refused(tls_stack: TlsStack) -> None:
    stack, pki, stranger = tls_stack.stack, tls_stack.pki, tls_stack.stranger
    hosts = stack.hosts
    ca = ("--ca", str(pki.ca.cert))
    gcs_tls = tls_endpoint(hosts.gcs)
    received: list[str] = []
    sub = stack.gcs_obs.session.declare_subscriber("rssiloc/*/probe/*", lambda s: received.append(str(s.key_expr)))
    try:
        probes = {  # all at once: each refusal costs the probe's connect timeout
            "no-cert": run_probe(hosts, stranger, "probe-no-cert", gcs_tls, f"rssiloc/{VEHICLE}/probe/no-cert", *ca),
            "rogue": run_probe(hosts, stranger, "probe-rogue", gcs_tls, f"rssiloc/{VEHICLE}/probe/rogue", *ca,
                               "--cert", str(pki.rogue.cert), "--key-file", str(pki.rogue.key)),
            "plain-tcp": run_probe(hosts, stranger, "probe-tcp", f"tcp/{hosts.gcs.addr}:{ROUTER_PORT}",
                                   f"rssiloc/{VEHICLE}/probe/plain-tcp"),
            "fleet": run_probe(hosts, stranger, "probe-fleet", gcs_tls, f"rssiloc/{VEHICLE}/probe/fleet", *ca,
                               "--cert", str(pki.vehicles[VEHICLE].cert),
                               "--key-file", str(pki.vehicles[VEHICLE].key)),
        }
        codes = {}
        for name, proc in probes.items():
            try:
                codes[name] = proc.wait(60)
            except subprocess.TimeoutExpired:
                codes[name] = -1
        logs = "\n".join(f"--- {n}: {p.log()[-800:]}" for n, p in probes.items())
        assert codes["fleet"] == 0, f"the control probe (fleet certificate) was not admitted: {codes}\n{logs}"
        wait_for(lambda: f"rssiloc/{VEHICLE}/probe/fleet" in received, 20, f"the control probe's put never "
                 f"reached the gcs: {received}\n{logs}")
        for name in ("no-cert", "rogue", "plain-tcp"):
            assert codes[name] == PROBE_REFUSED, f"{name} was not refused: {codes}\n{logs}"
        assert received == [f"rssiloc/{VEHICLE}/probe/fleet"], received
        assert all(r.running() for r in stack.routers.values())
    finally:
        sub.undeclare()


@pytest.mark.timeout(120)
def test_history_recovery_crosses_the_access_control(tls_stack: TlsStack) -> None:
    """What ingest and the GCS estimator do (AdvancedPublisher cache, AdvancedSubscriber history) is admitted: the
    cache's query, its replies under rssiloc/v1/** and the publisher's liveliness all pass the gcs router."""
    stack = tls_stack.stack
    bus = Bus(stack.uav_obs.session)
    n = 30
    for i in range(n):  # all before anyone at the gcs subscribes: only the cache can deliver them
        bus.publish(keys.rssi(VEHICLE, 1), msgspec.structs.replace(sample(VEHICLE, i), channel=1), cache=100)
    late = Observer.open(stack.hosts.gcs)
    try:
        late.count_samples(recover=True)
        wait_for(lambda: late.counts().get((VEHICLE, 1), 0) >= n, 60,
                 lambda: f"late gcs subscriber recovered {late.counts()} of {n}", list(stack.routers.values()))
        assert late.counts()[(VEHICLE, 1)] == n
    finally:
        late.close()


def calibration(vehicle: str) -> Calibration:
    return Calibration(t_ns=1_700_000_000_000_000_000, vehicle=vehicle, channel=2, p0_dbm=-55.0, d0_m=100.0, n=2.2,
                       sigma_db=4.0, n_samples=0, source="manual")


@pytest.mark.timeout(150)
def test_vehicle_receives_its_own_keys_never_another_vehicles(tls_stack: TlsStack) -> None:
    stack = tls_stack.stack
    gcs, uav = stack.gcs_obs.session, stack.uav_obs.session
    other = "v2"  # another vehicle's data at the gcs (from its own link, or the gcs's estimator for it)
    got: dict[str, int] = {}

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        got[key] = got.get(key, 0) + 1

    # the aircraft side subscribes to everything, as a curious or compromised onboard process would
    wide = uav.declare_subscriber("rssiloc/**", on_sample)
    narrow = uav.declare_subscriber(keys.rssi_all(other), on_sample)  # and asks for v2's rssi by name
    keys_other = [keys.rssi(other, 0), f"rssiloc/{other}/guidance/command", keys.estimate(other, 0, "gcs")]
    keys_own = [f"rssiloc/{VEHICLE}/guidance/command", keys.estimate(VEHICLE, 0, "gcs")]
    block = zenoh.CongestionControl.BLOCK
    pubs = {k: gcs.declare_publisher(k, encoding=zenoh.Encoding.APPLICATION_JSON, congestion_control=block)
            for k in keys_other + keys_own}
    try:
        # the vehicle's subscription reached the gcs router for v2's keys as well: only its egress rule can stop them
        wait_for(lambda: all(matching(p) for p in pubs.values()), 30,
                 "the uav subscription never reached the gcs side", list(stack.routers.values()))
        for i in range(N_PUTS):
            for k in keys_other + keys_own:  # v2's first on the same link and priority: had they passed, they'd be in
                pubs[k].put(encode(sample(other, i)) if k == keys.rssi(other, 0) else f'{{"i": {i}}}'.encode())
        wait_for(lambda: all(got.get(k, 0) >= N_PUTS for k in keys_own), 60,
                 lambda: f"the vehicle got {got} of {N_PUTS} puts on each of {keys_own}", list(stack.routers.values()))
        assert {k: got.get(k, 0) for k in keys_own} == dict.fromkeys(keys_own, N_PUTS)
        leaked = {k: n for k, n in got.items() if k.startswith(f"rssiloc/{other}/")}
        assert not leaked, f"vehicle {VEHICLE} received another vehicle's data: {leaked}"

        # cached data (AdvancedPublisher at the gcs, AdvancedSubscriber with history at the aircraft): a late join
        # gets the vehicle's own calibration, never v2's, and cannot even see that v2's publisher exists
        gcs_bus = Bus(gcs)
        for v in (other, VEHICLE):
            gcs_bus.publish(keys.calibration(v, 2), calibration(v), cache=10)
        history = Waiter()
        uav_bus = Bus(uav)
        uav_bus.subscribe(keys.calibration_all(), Calibration, history, history=True)
        assert history.wait(lambda: any(m.vehicle == VEHICLE for _k, m in history.items), 60), \
            f"the vehicle's own cached calibration never came back: {history.items}"
        def tokens(key_expr: str, prefix: str) -> list[str]:  # concrete tokens (not wildcard subscribers' own)
            found = [str(r.ok.key_expr) for r in uav.liveliness().get(key_expr, timeout=10.0) if r.ok is not None]
            return [k for k in found if k.startswith(prefix)]

        assert tokens(f"rssiloc/{VEHICLE}/calibration/2/@adv/pub/**", f"rssiloc/{VEHICLE}/"), \
            "the gcs publisher of the vehicle's own calibration is not visible to it"
        assert tokens(f"rssiloc/{other}/**/@adv/**", f"rssiloc/{other}/") == []
        # the liveliness round trips above crossed the link after every history reply: v2's would be here by now
        assert [m.vehicle for _k, m in history.items] == [VEHICLE], history.items
        assert all(r.running() for r in stack.routers.values())
    finally:
        wide.undeclare()
        narrow.undeclare()
        for p in pubs.values():
            p.undeclare()

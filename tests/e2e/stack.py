"""The deployment of deploy/README.md inside the two namespaces of netns.py, and a test observer on each side.

uav: `rssiloc router` (connects to the gcs over the link), ingest (MAVLink from the simulator on the uav's own
     loopback), the onboard estimator; gcs: `rssiloc router` (listens on the link), the gcs estimator, the recorder.
Every service is a client of its own host's router on tcp/127.0.0.1:7447; only the two routers talk over the radio.
An `Observer` is a client session of one router through its Unix socket; it watches liveliness, collects estimates,
and counts the samples it receives through an AdvancedSubscriber (history + recovery), like a GCS application.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh
import zenoh.ext as zext

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Estimate, RssiSample, ServiceStatus
from rssiloc.schemas.validation import decode
from rssiloc.services.runtime.bus.processes import LivelinessWatch, Proc
from tests.e2e.netns import Host, TwoHosts
from tests.harness import wait_until

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
QUIET = ("--no-multicast-scouting", "--log-level", "INFO")


# The router implementations the two-host tests run with: ours always; zenohd (the standalone Rust router, same
# zenoh version, same deploy/ configs) too when it is on PATH (`cargo install zenohd --version 1.10.2 --locked`).
ROUTERS: tuple[str, ...] = ("rssiloc", *(("zenohd",) if shutil.which("zenohd") else ()))


def router_args(host: Host, peer: Host | None, config: Path | None, extra: Sequence[str] = (),
                impl: str = "rssiloc") -> list[str]:
    """Router flags for `host`: listen on its loopback and Unix socket; the gcs also listens on the link, the uav
    connects to the gcs over it (the aircraft dials the ground). `impl` "rssiloc": `python -m` arguments of
    `rssiloc router`; "zenohd": the arguments of the zenohd program (the same flags, but -c for the config)."""
    args = ["--listen", host.local_endpoint, "--listen", host.sock_endpoint, "--no-multicast-scouting"]
    if impl == "rssiloc":
        args = ["rssiloc.services.runtime.bus.router", "--instance", host.role, *args, "--log-level", "INFO"]
    if config is not None:
        args += ["--config" if impl == "rssiloc" else "-c", str(config)]
    if peer is None:
        args += ["--listen", host.link_endpoint]
    else:
        args += ["--connect", peer.link_endpoint]
    return [*args, *extra]


def client_args(extra: Sequence[str] = ()) -> list[str]:
    return ["--mode", "client", "--connect", Host.local_endpoint, *QUIET, *extra]


wait_for = wait_until  # poll data with a deadline (not a readiness sleep), failing fast if a watched process died


@dataclass
class Observer:
    """A client session of one router (through its Unix socket), with what it has seen."""

    session: zenoh.Session
    watch: LivelinessWatch
    samples: dict[tuple[str, int], dict[int, RssiSample]] = field(default_factory=dict)
    estimates: list[tuple[float, Estimate]] = field(default_factory=list)  # (monotonic receive time, estimate)
    newest_t_ns: int = 0
    status: dict[str, ServiceStatus] = field(default_factory=dict)  # latest per instance
    lock: threading.Lock = field(default_factory=threading.Lock)
    _keep: list[Any] = field(default_factory=list)

    @classmethod
    def open(cls, host: Host, config: dict[str, Any] | None = None) -> Observer:
        conf = zenoh.Config()
        for k, v in {"mode": "client", "connect/endpoints": [host.sock_endpoint],
                     "scouting/multicast/enabled": False, "scouting/gossip/enabled": False,
                     "connect/timeout_ms": {"client": 20_000}, **(config or {})}.items():
            conf.insert_json5(k, json.dumps(v))
        session = zenoh.open(conf)
        watch = LivelinessWatch()
        obs = cls(session, watch)
        obs._keep.append(watch.attach(session))
        return obs

    def count_samples(self, recover: bool = True) -> None:
        """Count every RssiSample once per (vehicle, channel, t_ns); with `recover`, as an AdvancedSubscriber."""
        sub: Any
        if recover:
            sub = zext.declare_advanced_subscriber(
                self.session, keys.rssi_all(), self._on_sample,
                history=zext.HistoryConfig(detect_late_publishers=True),
                recovery=zext.RecoveryConfig(periodic_queries=None, heartbeat=True), subscriber_detection=True)
        else:
            sub = self.session.declare_subscriber(keys.rssi_all(), self._on_sample)
        self._keep.append(sub)

    def collect_estimates(self) -> None:
        self._keep.append(self.session.declare_subscriber(keys.estimate_all(), self._on_estimate))

    def collect_status(self, service: str) -> None:
        self._keep.append(self.session.declare_subscriber(keys.status("all", service), self._on_status))

    def _on_status(self, sample: zenoh.Sample) -> None:
        st = decode(ServiceStatus, sample.payload.to_bytes())
        with self.lock:
            self.status[st.instance] = st

    def counter(self, instance: str, name: str) -> int:
        with self.lock:
            st = self.status.get(instance)
            return st.counters.get(name, 0) if st else 0

    def _on_sample(self, sample: zenoh.Sample) -> None:
        s = decode(RssiSample, sample.payload.to_bytes())
        with self.lock:
            self.samples.setdefault((s.vehicle, s.channel), {})[s.t_ns] = s
            self.newest_t_ns = max(self.newest_t_ns, s.t_ns)

    def _on_estimate(self, sample: zenoh.Sample) -> None:
        est = decode(Estimate, sample.payload.to_bytes())
        with self.lock:
            self.estimates.append((time.monotonic(), est))

    def counts(self) -> dict[tuple[str, int], int]:
        with self.lock:
            return {k: len(v) for k, v in self.samples.items()}

    def estimates_of(self, site: str, since: float = 0.0) -> list[Estimate]:
        with self.lock:
            return [e for t, e in self.estimates if e.site == site and t >= since]

    def close(self) -> None:
        for entity in reversed(self._keep):
            with contextlib.suppress(Exception):
                entity.undeclare()
        self.session.close()


@dataclass
class Stack:
    """The services of one flight on the two hosts."""

    hosts: TwoHosts
    routers: dict[str, Proc]
    uav_obs: Observer
    gcs_obs: Observer
    services: dict[str, Proc] = field(default_factory=dict)

    def start(self, host: Host, name: str, module: str, *args: str) -> Proc:
        proc = self.hosts.spawn(host, name, [module, *args, *client_args(("--instance", name))])
        self.services[name] = proc
        return proc

    def close(self) -> None:
        for obs in (self.gcs_obs, self.uav_obs):
            with contextlib.suppress(Exception):
                obs.close()


def start_routers(hosts: TwoHosts, uav_config: Path | None = None, gcs_config: Path | None = None,
                  uav_obs_config: dict[str, Any] | None = None,
                  gcs_obs_config: dict[str, Any] | None = None, impl: str = "rssiloc") -> Stack:
    """Both routers (`impl`: see ROUTERS), an observer on each, and the proof that the link carries the routing."""
    program = None if impl == "rssiloc" else impl
    routers = {
        "gcs": hosts.spawn(hosts.gcs, "router-gcs", router_args(hosts.gcs, None, gcs_config, impl=impl), program),
        "uav": hosts.spawn(hosts.uav, "router-uav", router_args(hosts.uav, hosts.gcs, uav_config, impl=impl),
                           program),
    }
    for role, host in (("gcs", hosts.gcs), ("uav", hosts.uav)):
        wait_for(host.sock.exists, 20, f"router-{role} did not listen on {host.sock}", [routers[role]])
    gcs_obs = Observer.open(hosts.gcs, gcs_obs_config)
    uav_obs = Observer.open(hosts.uav, uav_obs_config)
    stack = Stack(hosts, routers, uav_obs, gcs_obs)
    # each observer's token, seen from the other side: the link carries the routing (whichever router it is)
    for role, obs in (("gcs", gcs_obs), ("uav", uav_obs)):
        obs._keep.append(obs.session.liveliness().declare_token(keys.alive("observer", role)))
    gcs_obs.watch.wait("observer", 2, 30, list(routers.values()))
    uav_obs.watch.wait("observer", 2, 30, list(routers.values()))
    return stack

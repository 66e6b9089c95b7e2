"""Two hosts on one machine: network namespaces `uav` and `gcs` joined by a veth pair shaped like a telemetry radio.

```
  rl-uav-<pid>  10.77.0.1/30  veth rlu<pid> ──tbf 57600 bit/s──  veth rlg<pid>  10.77.0.2/30  rl-gcs-<pid>
```
Both ends of the veth carry `tc qdisc tbf rate 57600bit` (a SiK 3DR-style radio at its default air rate, each way).
netem is not built into these kernels, nor are the tc `gact`/`police` actions, so loss is what a real radio link
also does: a short tbf queue tail-drops when a burst exceeds it (TCP retransmits), and an outage is the uav end of
the veth set down (carrier lost on both sides), as when the aircraft flies out of range.

Each namespace has its own loopback, so the services of a host reach their router on tcp/127.0.0.1:7447, exactly as
on a real companion computer. The test process stays in the root namespace and observes through each router's
Unix socket (file-system paths are not network-namespaced), so it never needs an address of its own on the link.

Everything needs root (CAP_NET_ADMIN); `require_root()` fails loudly rather than skipping. Names are unique per
process, and `TwoHosts.close()` (always called, from a `with`) stops the processes and deletes both namespaces;
namespaces left by a process that was SIGKILLed are removed by the next run (`remove_stale()`).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from tests.harness import REPO, Proc, child_env

RADIO_RATE = "57600bit"  # the paper's telemetry radio (SiK, 57600 baud air rate)
# tbf needs a bucket of at least one MTU-sized packet; the queue (latency) is a radio's small buffer: bursts above
# ~0.3 s of traffic are tail-dropped and TCP recovers them, as over the real radio
TBF_BURST_B = 1600
TBF_LATENCY = "300ms"
UAV_ADDR, GCS_ADDR, PREFIX_LEN = "10.77.0.1", "10.77.0.2", 30  # private, only inside our own namespaces
ROUTER_PORT = 7447
NS_RE = re.compile(r"^rl-(?:uav|gcs)-(\d+)$")


class NeedRoot(RuntimeError):
    """The two-host tests need root and iproute2; raised, never skipped (CI runs them as root)."""


def require_root() -> None:
    missing = [tool for tool in ("ip", "tc") if shutil.which(tool) is None]
    if os.geteuid() != 0 or missing:
        raise NeedRoot(
            f"the netns end-to-end tests need root and iproute2 (euid={os.geteuid()}, missing={missing}); "
            "run `sudo make e2e-netns` (scripts/e2e_netns.sh installs iproute2 if it is missing)")


def sh(*argv: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run an iproute2 command; a failure raises with its stderr (never silently half a topology)."""
    res = subprocess.run(list(argv), capture_output=True, text=True, timeout=30)
    if check and res.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({res.returncode}): {res.stderr.strip()}")
    return res


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale() -> list[str]:
    """Delete rl-uav-<pid>/rl-gcs-<pid> namespaces whose creating process is gone; returns their names."""
    out = sh("ip", "netns", "list", check=False).stdout
    removed = []
    for line in out.splitlines():
        name = line.split()[0] if line.split() else ""
        m = NS_RE.match(name)
        if m and not _pid_alive(int(m.group(1))):
            sh("ip", "netns", "del", name, check=False)
            removed.append(name)
    return removed


@dataclass
class Host:
    """One namespace: its name, address on the link, veth end, and the Unix socket its router also listens on."""

    role: str
    ns: str
    addr: str
    dev: str
    sock: Path

    @property
    def sock_endpoint(self) -> str:
        return f"unixsock-stream/{self.sock}"

    @property
    def link_endpoint(self) -> str:
        return f"tcp/{self.addr}:{ROUTER_PORT}"

    local_endpoint = f"tcp/127.0.0.1:{ROUTER_PORT}"


@dataclass
class TwoHosts:
    """The `uav` and `gcs` namespaces, the shaped veth between them, and the processes started inside them."""

    uav: Host
    gcs: Host
    work: Path
    procs: list[Proc] = field(default_factory=list)

    @classmethod
    def create(cls, work: Path, rate: str = RADIO_RATE) -> TwoHosts:
        require_root()
        remove_stale()
        pid = os.getpid()
        # Unix socket paths must stay under 108 bytes: a short directory of our own, removed in close()
        sockdir = Path(tempfile.mkdtemp(prefix="rl-"))
        uav = Host("uav", f"rl-uav-{pid}", UAV_ADDR, f"rlu{pid}"[:15], sockdir / "uav.sock")
        gcs = Host("gcs", f"rl-gcs-{pid}", GCS_ADDR, f"rlg{pid}"[:15], sockdir / "gcs.sock")
        hosts = cls(uav, gcs, work)
        try:
            for h in (uav, gcs):
                sh("ip", "netns", "add", h.ns)
            sh("ip", "link", "add", uav.dev, "netns", uav.ns, "type", "veth", "peer", "name", gcs.dev, "netns", gcs.ns)
            for h in (uav, gcs):
                sh("ip", "-n", h.ns, "addr", "add", f"{h.addr}/{PREFIX_LEN}", "dev", h.dev)
                sh("ip", "-n", h.ns, "link", "set", "lo", "up")
                sh("ip", "-n", h.ns, "link", "set", h.dev, "up")
                sh("tc", "-n", h.ns, "qdisc", "add", "dev", h.dev, "root", "tbf", "rate", rate,
                   "burst", str(TBF_BURST_B), "latency", TBF_LATENCY)
        except Exception:
            hosts.close()
            raise
        return hosts

    # -- the link -----------------------------------------------------------------------------------------------
    def link_down(self) -> None:
        """The radio loses the link: the uav end goes down, so the gcs end loses its carrier too."""
        sh("ip", "-n", self.uav.ns, "link", "set", self.uav.dev, "down")

    def link_up(self) -> None:
        sh("ip", "-n", self.uav.ns, "link", "set", self.uav.dev, "up")

    def tc_stats(self) -> dict[str, dict[str, int]]:
        """Bytes, packets and tail drops of each end's tbf: {role: {"bytes", "packets", "dropped"}}."""
        stats = {}
        for h in (self.uav, self.gcs):
            text = sh("tc", "-n", h.ns, "-s", "qdisc", "show", "dev", h.dev).stdout
            m = re.search(r"Sent (\d+) bytes (\d+) pkt \(dropped (\d+)", text)
            stats[h.role] = dict(zip(("bytes", "packets", "dropped"), map(int, m.groups()), strict=True)) if m \
                else {"bytes": 0, "packets": 0, "dropped": 0}
        return stats

    # -- processes ----------------------------------------------------------------------------------------------
    def spawn(self, host: Host, name: str, argv: Sequence[str], program: str | None = None) -> Proc:
        """Start `python -m argv...` (or `program argv...`) inside `host`'s namespace, in its own session, output to
        work/logs/name.log."""
        log_dir = self.work / "logs"
        log_dir.mkdir(parents=True, exist_ok=True)
        log_path = log_dir / f"{name}.log"
        with open(log_path, "wb") as out:
            # `ip netns exec` execs the program, so the pid (and process group) is the Python service itself
            popen = subprocess.Popen(
                ["ip", "netns", "exec", host.ns, *([program] if program else [sys.executable, "-m"]), *argv],
                cwd=REPO, env=child_env(),
                stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
            )
        proc = Proc(name, popen, log_path)
        self.procs.append(proc)
        return proc

    def close(self) -> None:
        for proc in reversed(self.procs):
            with contextlib.suppress(Exception):
                proc.stop(timeout=10)
        for h in (self.uav, self.gcs):
            sh("ip", "netns", "del", h.ns, check=False)
        shutil.rmtree(self.uav.sock.parent, ignore_errors=True)


@contextlib.contextmanager
def two_hosts(work: Path, rate: str = RADIO_RATE) -> Iterator[TwoHosts]:
    hosts = TwoHosts.create(work, rate)
    try:
        yield hosts
    finally:
        hosts.close()

"""`rssiloc status` (issue 26 item 8: `--json` where a command's output is data): on a bus with an estimator and a
recorder running, it lists them (and the router) alive with their newest counters, as a table and as JSON; alone on
a bus it says so and exits 1; a bad flag is exit 2 before any session."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.harness import REPO, child_env, local_bus

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]


def status(flags: list[str], *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rssiloc", "status", *flags, "--log-level", "WARNING", *extra],
                          cwd=REPO, env=child_env(), capture_output=True, text=True, timeout=90)


def test_status_lists_the_live_services_and_their_counters(tmp_path: Path) -> None:
    with local_bus(tmp_path / "logs") as bus:
        bus.start("estimator", "rssiloc", "estimator", "--site", "gcs", "--instance", "est-a")
        rec = bus.start("recorder", "rssiloc", "recorder", "--out", str(tmp_path / "out.mcap"), "--instance", "rec-a",
                        "--status-period-s", "0.2")
        bus.wait_alive("estimator")
        bus.wait_alive("recorder", proc=rec)
        run = status(bus.client_flags(), "--json", "--wait-s", "30")
        assert run.returncode == 0, run.stderr
        services = {(s["service"], s["instance"]): s for s in json.loads(run.stdout)["services"]}
        assert {("estimator", "est-a"), ("recorder", "rec-a")} <= set(services)
        assert any(k[0] == "router" for k in services)  # the router holds a token too
        assert all(s["alive"] for s in services.values() if s["service"] != "status")
        assert not any(k[0] == "status" for k in services)  # not itself
        assert services[("recorder", "rec-a")]["statuses"], "the recorder's status (1 Hz, cached) was heard"
        assert all(isinstance(v, int) for st in services[("recorder", "rec-a")]["statuses"]
                   for v in st["counters"].values())
        table = status(bus.client_flags(), "--wait-s", "30")
        assert table.returncode == 0 and "estimator" in table.stdout and "rec-a" in table.stdout, table.stderr


def test_an_empty_bus_is_exit_1() -> None:
    run = status(["--mode", "peer", "--no-multicast-scouting"], "--wait-s", "0.5")  # a lone peer: nobody else
    assert run.returncode == 1 and "no rssiloc service heard" in run.stdout, run.stderr


def test_a_bad_flag_is_one_line_and_exit_2() -> None:
    run = status(["--no-multicast-scouting"], "--wait-s", "-1")
    assert run.returncode == 2 and "--wait-s" in run.stderr and "Traceback" not in run.stderr

"""tests/support/cli_run.py runs a command in the test process as a child runs it: the same exit status, stdout and
stderr (log lines included) as `python -m rssiloc`, and pytest's logging as it was afterwards."""

from __future__ import annotations

import logging
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.harness import REPO, child_env
from tests.support.cli_run import run_in_process

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]
STAMP = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3} ", re.MULTILINE)  # logging's asctime: differs per run


def test_a_command_in_process_says_what_its_child_says(tmp_path: Path) -> None:
    csv = tmp_path / "f.csv"  # six readings: a self-calibration (two INFO log lines), then no estimate (exit 1)
    csv.write_text("time_s,lat,lon,alt_m,channel,rssi_dbm\n" + "".join(
        f"{i},{40.8 + i * 1e-4},{29.3 + (i % 2) * 2e-4},100,0,{-60 - i}\n" for i in range(6)))
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    argv = ("estimate", str(csv), "--method", "svd,ml")
    here = run_in_process(*argv)
    child = subprocess.run([sys.executable, "-m", "rssiloc", *argv], cwd=REPO, env=child_env(), capture_output=True,
                           text=True, timeout=60)
    assert here.returncode == child.returncode == 1, (here.stderr, child.stderr)
    assert here.stdout == child.stdout, (here.stdout, child.stdout)
    assert STAMP.sub("", here.stderr) == STAMP.sub("", child.stderr), (here.stderr, child.stderr)
    assert "INFO rssiloc.estimate: channel 0 self-calibration" in here.stderr
    assert root.handlers == handlers and root.level == level


def test_argparse_exits_become_exit_statuses() -> None:
    assert run_in_process("recover", "--help").returncode == 0
    bad = run_in_process("recover")
    assert bad.returncode == 2 and bad.stderr.startswith("usage: rssiloc recover") and bad.stdout == ""

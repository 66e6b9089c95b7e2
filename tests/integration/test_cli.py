"""The command-line contract: every command answers --help; every service takes the zenoh flags."""

from __future__ import annotations

import subprocess
import sys

import pytest

from rssiloc.services.cli import COMMANDS
from tests.harness import REPO, child_env

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]
SERVICES = ("simulate", "ingest", "estimator", "recorder", "replay", "router", "calibrate")
ZENOH_FLAGS = ("--mode", "--connect", "--listen", "--config", "--no-multicast-scouting")
REQUIRED = ("simulate", "ingest", "estimator", "recorder", "replay", "estimate", "report", "demo")


def run(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *argv], cwd=REPO, env=child_env(), capture_output=True, text=True,
                          timeout=50, stdin=subprocess.DEVNULL)


def test_every_required_command_exists() -> None:
    assert set(REQUIRED) <= set(COMMANDS)
    top = run("-m", "rssiloc", "--help")
    assert top.returncode == 0
    for name in REQUIRED:
        assert name in top.stdout


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_help(name: str) -> None:
    result = run("-m", "rssiloc", name, "--help")
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("usage: rssiloc " + name)
    if name in SERVICES:
        for flag in ZENOH_FLAGS:
            assert flag in result.stdout, f"{name} lacks {flag}"


@pytest.mark.parametrize("package", ["ingest", "estimator", "recorder", "simulator"])
def test_python_dash_m_works_too(package: str) -> None:
    result = run("-m", f"rssiloc.services.{package}", "--help")
    assert result.returncode == 0, result.stderr
    assert "--no-multicast-scouting" in result.stdout


def test_unknown_command_is_a_clear_error() -> None:
    result = run("-m", "rssiloc", "fly-to-the-moon")
    assert result.returncode == 2
    assert "unknown command" in result.stderr


def test_no_command_prints_usage_and_exits_2() -> None:
    result = run("-m", "rssiloc")
    assert result.returncode == 2
    assert result.stderr.startswith("usage: rssiloc <command>") and result.stdout == ""

"""The estimator's commands: a bad flag exits 2 with one line before any network work (no router
exists here at all: a command that opened a session first would hang or fail otherwise)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.harness import REPO, child_env, free_port

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]


def run(module: str, *args: str) -> subprocess.CompletedProcess[str]:
    nowhere = f"tcp/127.0.0.1:{free_port()}"  # nothing listens: a session would fail, not exit 2 with the flag
    return subprocess.run([sys.executable, "-m", module, *args, "--mode", "client", "--connect", nowhere],
                          cwd=REPO, env=child_env(), capture_output=True, text=True, timeout=20)


@pytest.mark.parametrize(("args", "names"), [
    (("--site", "gcs", "--vehicle", "a/b"), "--vehicle"),
    (("--site", "gcs", "--vehicle", "**"), "--vehicle"),
    (("--site", "gcs", "--fuse", "a/b"), "--fuse"),
    (("--site", "a/b"), "--site"),
    (("--site", "gcs", "--p0", "nan", "--d0", "100", "--n", "2"), "--p0"),
    (("--site", "gcs", "--p0", "-40", "--d0", "100", "--n", "inf"), "--n"),
    (("--site", "gcs", "--p0", "-40"), "--p0, --d0 and --n go together"),
    (("--site", "gcs", "--max-tracks", "0"), "--max-tracks"),
])
def test_estimator_refuses_bad_flags_before_any_session(args: tuple[str, ...], names: str) -> None:
    r = run("rssiloc.services.estimator", *args)
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rssiloc estimator: error:") and names in lines[0], r.stderr
    assert "ready" not in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize(("args", "names"), [
    (("--p0", "nan", "--d0", "100", "--n", "2"), "--p0"),
    (("--p0", "-40", "--d0", "100", "--n", "2", "--sigma", "inf"), "--sigma"),
    (("--p0", "-40", "--d0", "100", "--n", "20"), "'n'"),
    (("--p0", "-40", "--d0", "0", "--n", "2"), "'d0_m'"),
    (("--p0", "99", "--d0", "100", "--n", "2"), "'p0_dbm'"),
    (("--p0", "-40", "--d0", "100", "--n", "2", "--vehicle", "a/b"), "vehicle"),
    (("--p0", "-40", "--d0", "100", "--n", "2", "--linger", "-1"), "--linger"),
])
def test_calibrate_refuses_bad_flags_before_any_session(args: tuple[str, ...], names: str) -> None:
    r = run("rssiloc.services.estimator.calibrate", "--channel", "0", *args)
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rssiloc calibrate: error:") and names in lines[0], r.stderr

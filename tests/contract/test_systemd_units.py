"""deploy/systemd's units pass `systemd-analyze verify` (with the unit's rssiloc path pointed at this venv's), and
every rssiloc command they run, with deploy/systemd/rssiloc.env.example's values, parses and passes its checks."""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.contract.test_readme_commands import test_documented_command_parses as parses

REPO = Path(__file__).resolve().parents[2]
UNITS = REPO / "deploy" / "systemd"
INSTALLED = "/opt/rssiloc/.venv/bin/rssiloc"  # where deploy/README.md installs rssiloc on a companion computer


def env_example() -> dict[str, str]:
    pairs = (line.split("=", 1) for line in (UNITS / "rssiloc.env.example").read_text().splitlines()
             if line and not line.startswith("#"))
    return {k: v for k, v in pairs}


def test_the_units_verify(tmp_path: Path) -> None:
    tool = shutil.which("systemd-analyze")
    assert tool, "systemd-analyze not on PATH: scripts/ensure_net_tools.sh installs systemd (make test runs it)"
    here = str(Path(sys.executable).parent / "rssiloc")
    for unit in UNITS.glob("*.service"):
        (tmp_path / unit.name).write_text(unit.read_text().replace(INSTALLED, here))
    units = sorted(str(p) for p in tmp_path.glob("*.service"))
    assert len(units) >= 8
    out = subprocess.run([tool, "verify", "--man=no", *units], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and not out.stderr.strip(), out.stderr


@pytest.mark.parametrize("unit", sorted(p.name for p in UNITS.glob("*.service")))
def test_each_units_command_parses(unit: str) -> None:
    text = (UNITS / unit).read_text()
    (exec_line,) = re.findall(r"^ExecStart=(.*)$", text, flags=re.M)
    env = env_example()
    argv = shlex.split(exec_line)
    if argv[:2] == ["/bin/sh", "-c"]:  # the recorder's shell line: its command, the file name given
        argv = shlex.split(argv[2].replace("exec ", "", 1).replace("$(date -u +%%Y%%m%%dT%%H%%M%%SZ)", "flight"))
    words: list[str] = []
    for w in argv:
        if w.startswith("$") and w[1:] in env:
            words += shlex.split(env[w[1:]])
        else:
            words.append(w.replace("%i", "onboard"))
    assert words[0] == INSTALLED
    parses(f"deploy/systemd/{unit}", shlex.join(["rssiloc", *words[1:]]))

"""Issue 13 item 2: `rssiloc mavlink dialect --install-pymavlink` makes stock `mavlogdump.py --dialect rssiloc` print
RSSI_SCAN. Run against a copy of pymavlink (a tree of symlinks to the project venv's, with a real dialects/v20/), so
the shared venv's pymavlink is never modified."""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pymavlink
import pytest

from tests.harness import REPO
from tests.support.scan_tlog import write_scan_tlog


def pymavlink_copy(dest: Path) -> Path:
    """dest/pymavlink: symlinks to the installed pymavlink's files, except that dialects/ and dialects/v20/ are real
    directories (what is written there stays in the copy; any rssiloc.* already in the original is left out) and
    generator/'s modules are real copies (mavutil finds the dialect directory it auto-generates into from
    realpath(generator/mavgen.py): a symlink would lead it back to the original). Returns the PYTHONPATH entry."""
    real = Path(pymavlink.__file__).parent

    def farm(src: Path, dst: Path, own: dict[str, dict], copy_files: bool = False) -> None:
        dst.mkdir()
        for entry in src.iterdir():
            if entry.name == "__pycache__" or entry.name.startswith("rssiloc."):
                continue
            if entry.name in own:
                farm(entry, dst / entry.name, own[entry.name], copy_files=entry.name == "generator")
            elif copy_files and entry.is_file():
                shutil.copy2(entry, dst / entry.name)
            else:
                os.symlink(entry, dst / entry.name)

    dest.mkdir(parents=True, exist_ok=True)
    farm(real, dest / "pymavlink", {"dialects": {"v20": {}}, "generator": {}})
    return dest


def stock_script(name: str) -> Path:
    """One of the scripts pip installed with pymavlink (in the venv's bin/), found through pymavlink's RECORD."""
    dist = importlib.metadata.distribution("pymavlink")
    found = [Path(str(dist.locate_file(f))).resolve() for f in dist.files or [] if f.name == name]
    assert found and found[0].is_file(), f"pymavlink installed no {name}"
    return found[0]


def stock_state() -> dict[str, tuple[int, int]]:
    """name -> (size, mtime_ns) in the original pymavlink's dialects/v20 and generator/."""
    real = Path(pymavlink.__file__).parent
    return {f"{d}/{p.name}": (p.stat().st_size, p.stat().st_mtime_ns)
            for d in ("dialects/v20", "generator") for p in (real / d).iterdir() if p.is_file()}


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_install_pymavlink_makes_stock_mavlogdump_print_rssi_scan(tmp_path: Path) -> None:
    stock_before = stock_state()
    path = pymavlink_copy(tmp_path / "pm")
    env = {**os.environ, "PYTHONPATH": str(path), "OMP_NUM_THREADS": "1"}
    tlog = tmp_path / "flight.tlog"
    scans = write_scan_tlog(tlog, n=20)
    mavlogdump = stock_script("mavlogdump.py")
    dump = [sys.executable, str(mavlogdump), "--dialect", "rssiloc", "--types", "RSSI_SCAN", str(tlog)]

    before = subprocess.run(dump, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=60)
    # the step is needed: stock pymavlink has no rssiloc (the FileNotFoundError)
    assert before.returncode != 0 and "RSSI_SCAN {" not in before.stdout
    assert "FileNotFoundError" in before.stderr and "rssiloc.xml" in before.stderr, before.stderr[-2000:]

    inst = subprocess.run([sys.executable, "-m", "rssiloc", "mavlink", "dialect", "--install-pymavlink"], env=env,
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert inst.returncode == 0, inst.stderr[-3000:]
    v20 = path / "pymavlink" / "dialects" / "v20"
    assert (v20 / "rssiloc.xml").read_bytes() == (REPO / "schemas" / "mavlink" / "rssiloc.xml").read_bytes()
    assert not (v20 / "rssiloc.py").is_symlink() and str(v20 / "rssiloc.py") in inst.stdout

    after = subprocess.run(dump, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert after.returncode == 0, after.stderr[-3000:]
    lines = [line for line in after.stdout.splitlines() if "RSSI_SCAN {" in line]
    assert len(lines) == scans, after.stdout[-3000:]
    assert "time_usec : 1714554000000000" in lines[0] and "rssi : [" in lines[0] and "32767" in lines[0]
    assert stock_state() == stock_before  # the shared venv's pymavlink is untouched


@pytest.mark.integration
@pytest.mark.timeout(120)
@pytest.mark.parametrize("form", ["package", "dialects", "python"])
def test_install_into_another_environments_pymavlink(form: str, tmp_path: Path) -> None:
    """`--into PATH` writes into another environment's pymavlink (MAVProxy's, say), named by its package directory,
    its dialects/v20 or its python; that environment's stock mavlogdump then decodes RSSI_SCAN."""
    stock_before = stock_state()
    path = pymavlink_copy(tmp_path / "pm")
    v20 = path / "pymavlink" / "dialects" / "v20"
    if form == "python":  # that environment's interpreter: this python with the copy first on its path
        into = tmp_path / "other-python"
        into.write_text(f"#!/bin/sh\nPYTHONPATH={path} exec {sys.executable} \"$@\"\n")
        into.chmod(0o755)
    else:
        into = path / "pymavlink" if form == "package" else v20
    inst = subprocess.run([sys.executable, "-m", "rssiloc", "mavlink", "dialect", "--install-pymavlink", "--into",
                           str(into), "--json"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert inst.returncode == 0, inst.stderr[-3000:]
    assert json.loads(inst.stdout)["installed"] == [str(v20 / "rssiloc.xml"), str(v20 / "rssiloc.py")]
    tlog = tmp_path / "flight.tlog"
    scans = write_scan_tlog(tlog, n=5)
    env = {**os.environ, "PYTHONPATH": str(path), "OMP_NUM_THREADS": "1"}
    dump = [sys.executable, str(stock_script("mavlogdump.py")), "--dialect", "rssiloc", "--types", "RSSI_SCAN",
            str(tlog)]
    after = subprocess.run(dump, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert after.returncode == 0, after.stderr[-3000:]
    assert sum("RSSI_SCAN {" in line for line in after.stdout.splitlines()) == scans
    assert stock_state() == stock_before


def test_into_a_path_that_is_no_pymavlink_is_a_clear_error(tmp_path: Path) -> None:
    out = subprocess.run([sys.executable, "-m", "rssiloc", "mavlink", "dialect", "--install-pymavlink", "--into",
                          str(tmp_path)], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "not a pymavlink package" in out.stderr

"""Issue 13 item 2: the MAVLink dialect is built into the wheel, and an installed rssiloc never writes at run time.

A wheel is built (with build isolation: the declared build requirements are all it has) from a copy of the work tree
that holds a decoy `services/runtime/_generated/` (so the wheel cannot depend on whether `make setup` ran), installed
with --no-deps into a fresh venv owned by root (the dependencies come from the project's .venv through a .pth line),
and run as the unprivileged user `nobody`: `rssiloc --version`, `rssiloc estimate FLIGHT.tlog`, and
`rssiloc ingest --mavlink FLIGHT.tlog` on a loopback router. Nothing in the venv may change.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import tomllib
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from tests.harness import REPO, LocalBus
from tests.support.scan_tlog import SCANS, write_scan_tlog

# one worker for the module (make test's --dist loadgroup): `installed` is module-scoped, so each worker that ran one of
# these tests built the wheel and its venv again
pytestmark = pytest.mark.xdist_group("install-wheel")
USER = "nobody"
COPY_IGNORE = shutil.ignore_patterns(".git", ".venv", "out", "build", "*.egg-info", "_generated", "__pycache__",
                                     ".*_cache", ".hypothesis", "*.mcap", "*.tlog")


def tree_state(root: Path) -> dict[str, tuple[int, int]]:
    """path -> (size, mtime_ns) of every file and directory under root: any write shows."""
    state = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath, name)
            st = p.lstat()
            state[str(p.relative_to(root))] = (st.st_size, st.st_mtime_ns)
    return state


def as_user(*argv: str) -> list[str]:
    """argv run as USER with a clean environment (no PYTHONPATH: only the fresh venv's own paths)."""
    runuser = shutil.which("runuser")
    assert os.geteuid() == 0, "this test must run as root: it installs into a root-owned venv, then switches user"
    assert runuser is not None, "runuser (util-linux) is needed to run as an unprivileged user"
    return [runuser, "-u", USER, "--", *argv]


def base_python() -> str:
    """A Python of this minor version that USER may execute: this venv's base interpreter, or (when that lives in
    root's 0700 home, as pyenv's does) the system's. The venv's compiled dependencies need the same minor version."""
    name = f"python{sys.version_info.major}.{sys.version_info.minor}"
    for candidate in (getattr(sys, "_base_executable", sys.executable), f"/usr/bin/{name}", f"/usr/local/bin/{name}"):
        if os.path.exists(candidate) and subprocess.run(as_user(candidate, "-c", "pass"), capture_output=True,
                                                        timeout=30).returncode == 0:
            return candidate
    raise AssertionError(f"no {name} that {USER} may execute (tried the base interpreter and /usr/bin, /usr/local/bin)")


def dependency_dirs() -> list[str]:
    """The directories the dependencies in pyproject.toml are imported from here (the project's venv)."""
    dirs = []
    for requirement in tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]:
        name = re.split(r"[<>=!~ \[;]", requirement, maxsplit=1)[0]
        d = str(Path(str(importlib.metadata.distribution(name).locate_file(""))).resolve())
        if d not in dirs:
            dirs.append(d)
    return dirs


def user_env(home: Path) -> dict[str, str]:
    return {"PATH": "/usr/bin:/bin", "HOME": str(home), "LANG": "C.UTF-8", "OMP_NUM_THREADS": "1",
            "PYTHONUNBUFFERED": "1"}


@pytest.fixture(scope="module")
def installed() -> Iterator[dict[str, Path]]:
    """Wheel built, venv made and the wheel installed (all as root), user files in a place `nobody` can read."""
    root = Path(tempfile.mkdtemp(prefix="rssiloc-install-"))
    try:
        root.chmod(0o755)  # pytest's tmp_path is 0700 to root: nobody could not even reach the venv
        src = root / "src"
        shutil.copytree(REPO, src, ignore=COPY_IGNORE)
        decoy = src / "services" / "runtime" / "_generated"
        decoy.mkdir()
        (decoy / "__init__.py").write_text("")
        (decoy / "rssiloc_mavlink.py").write_text("raise ImportError('decoy: a stale make-setup module')\n")
        wheels = root / "wheels"
        build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", str(src), "-w", str(wheels)],
                               capture_output=True, text=True, timeout=180)
        assert build.returncode == 0, build.stderr[-4000:]
        (wheel,) = wheels.glob("rssiloc-*.whl")

        venv = root / "venv"
        subprocess.run([base_python(), "-m", "venv", "--without-pip", str(venv)], check=True, timeout=60)
        py = venv / "bin" / "python"
        inst = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q",
                               str(wheel)], capture_output=True, text=True, timeout=120)
        assert inst.returncode == 0, inst.stderr[-4000:]
        purelib = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                                      capture_output=True, text=True, check=True).stdout.strip())
        # the dependencies (numpy, zenoh, pymavlink, ...) from the project's venv, as a plain path line: the .pth
        # files there (the editable finder of the checkout among them) are not processed from it
        (purelib / "deps.pth").write_text("".join(f"{p}\n" for p in dependency_dirs()))

        data = root / "data"
        data.mkdir()
        tlog = data / "flight.tlog"
        write_scan_tlog(tlog)
        home = root / "home"
        home.mkdir()
        shutil.chown(home, USER)
        yield {"root": root, "wheel": wheel, "venv": venv, "py": py, "purelib": purelib, "tlog": tlog,
               "home": home}
    finally:
        shutil.rmtree(root, ignore_errors=True)


@pytest.mark.integration
@pytest.mark.timeout(240)
def test_wheel_holds_the_generated_dialect_under_rssiloc_only(installed: dict[str, Path]) -> None:
    with zipfile.ZipFile(installed["wheel"]) as z:
        names = z.namelist()
        tops = {n.split("/")[0] for n in names}
        assert {t for t in tops if not t.endswith(".dist-info")} == {"rssiloc"}, tops  # no schemas/, services/
        generated = z.read("rssiloc/services/runtime/_generated/rssiloc_mavlink.py").decode()
        digest = z.read("rssiloc/services/runtime/_generated/rssiloc_mavlink.sha256").decode().strip()
        packaged_xml = z.read("rssiloc/schemas/mavlink/rssiloc.xml")
    assert "decoy" not in generated and "MAVLINK_MSG_ID_RSSI_SCAN = 51000" in generated
    assert generated == Path(str(mavlink_dialect.load().__file__)).read_text()  # mavgen is deterministic: same bytes
    assert 'WIRE_PROTOCOL_VERSION = "2.0"' in generated
    assert packaged_xml == mavlink_dialect.XML.read_bytes()
    assert digest == mavlink_dialect.xml_digest()


@pytest.mark.integration
@pytest.mark.timeout(240)
def test_wheel_holds_the_browser_map_page(installed: dict[str, Path]) -> None:
    page = REPO / "services/view/map_page.html"  # `rssiloc view` serves it from its package (package-data)
    with zipfile.ZipFile(installed["wheel"]) as z:
        assert z.read("rssiloc/services/view/map_page.html") == page.read_bytes()


@pytest.mark.integration
@pytest.mark.timeout(240)
def test_unprivileged_user_runs_estimate_and_ingest_and_writes_nothing(installed: dict[str, Path],
                                                                       bus: LocalBus) -> None:
    venv, home = installed["venv"], installed["home"]
    env = user_env(home)
    before = tree_state(venv)
    assert venv.stat().st_uid == 0 and not (venv.stat().st_mode & 0o022)  # root's, not writable by others

    where = subprocess.run(as_user(str(installed["py"]), "-c", "import rssiloc, rssiloc.services.runtime.mavlink."
                                   "dialect as d; m = d.load(); print(rssiloc.__file__); print(m.__file__); "
                                   "print(d.CHECKOUT)"),
                           env=env, cwd=home, capture_output=True, text=True, timeout=60)
    assert where.returncode == 0, where.stderr
    init, module, checkout = where.stdout.split()
    assert Path(init).is_relative_to(installed["purelib"]), init  # the wheel's, not the checkout's editable one
    assert Path(module) == installed["purelib"] / "rssiloc/services/runtime/_generated/rssiloc_mavlink.py"
    assert checkout == "False"

    rssiloc = str(venv / "bin" / "rssiloc")
    version = subprocess.run(as_user(rssiloc, "--version"), env=env, cwd=home, capture_output=True, text=True,
                             timeout=60)
    assert version.returncode == 0 and version.stdout.startswith("rssiloc "), version

    est = subprocess.run(as_user(rssiloc, "estimate", str(installed["tlog"]), "--json"), env=env, cwd=home,
                         capture_output=True, text=True, timeout=120)
    assert est.returncode == 0, est.stderr[-4000:]
    assert "Traceback" not in est.stderr and json.loads(est.stdout), est.stdout[-2000:]

    got: list[str] = []
    cond = threading.Condition()

    def on_sample(sample: object) -> None:
        with cond:
            got.append(str(sample.key_expr))  # type: ignore[attr-defined]
            cond.notify_all()

    sub = bus.session.declare_subscriber("rssiloc/**", on_sample)
    try:
        ingest = subprocess.run(as_user(rssiloc, "ingest", "--mavlink", str(installed["tlog"]), "--status-period-s",
                                        "0.2", *bus.client_flags()),
                                env=env, cwd=home, capture_output=True, text=True, timeout=120)
        assert ingest.returncode == 0, ingest.stderr[-4000:]
        assert "Traceback" not in ingest.stderr and "PermissionError" not in ingest.stderr, ingest.stderr[-4000:]
        assert f"'samples': {SCANS}" in ingest.stderr, ingest.stderr[-4000:]  # every scan decoded and published
        with cond:
            assert cond.wait_for(lambda: any("/status/ingest" in k for k in got), timeout=30), got[-20:]
        assert any("/rssi/" in k for k in got), sorted(set(got))
    finally:
        sub.undeclare()
    assert tree_state(venv) == before  # no module generated, no bytecode, nothing

"""The rssiloc MAVLink dialect: generated from `schemas/mavlink/rssiloc.xml` by pymavlink's mavgen.

Generated code is a build product, never committed and never written at run time by an installed package:
- building the package (`pip install .`, `pip wheel .`, `python -m build`: setup.py's build_py) generates it into
  the wheel as `rssiloc/services/runtime/_generated/rssiloc_mavlink.py`, beside the SHA-256 of the XML it came from;
- in a source checkout (`make setup`, `pip install -e .`, `python -m rssiloc.services.runtime.mavlink.dialect`) it is
  generated into the checkout's git-ignored `services/runtime/_generated/`.

`load()` imports that module. In a source checkout whose XML (or pymavlink's common.xml) changed since, it regenerates
the module first if the checkout's `_generated/` is writable, and otherwise raises DialectError telling to run
`make setup`: a checkout cannot run with a dialect that differs from its XML (both ends of a link must use the
identical XML, or CRC_EXTRA rejects every RSSI_SCAN). An installed package never writes: it imports what was built.

Wire protocol 2.0 is required: with 1.0, message ids above 255 (RSSI_SCAN is 51000) are silently dropped.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import os
import shutil
import sys
import tempfile
import threading
from pathlib import Path
from types import ModuleType

import pymavlink
from pymavlink.generator import mavgen

HERE = Path(__file__).resolve().parents[1]  # services/runtime (checkout) or site-packages/rssiloc/services/runtime
ROOT = HERE.parents[1]  # the checkout, or site-packages/rssiloc: schemas/ is beside services/ in both
XML = ROOT / "schemas" / "mavlink" / "rssiloc.xml"
OUT_DIR = HERE / "_generated"
MODULE_NAME = "rssiloc_mavlink"
MODULE_PATH = OUT_DIR / f"{MODULE_NAME}.py"
HASH_PATH = OUT_DIR / f"{MODULE_NAME}.sha256"
INCLUDES = ("common.xml", "standard.xml", "minimal.xml")  # common includes standard includes minimal
# A source checkout has its build files beside services/; an installed package (site-packages/rssiloc) has not.
CHECKOUT = (ROOT / "pyproject.toml").is_file() and (ROOT / "setup.py").is_file()

_lock = threading.Lock()
_module: ModuleType | None = None


class DialectError(RuntimeError):
    """The dialect module is missing or stale and may not be (re)generated here."""


def stock_dir() -> Path:
    """pymavlink's own v2.0 dialect directory (common.xml and its includes, and the stock generated modules)."""
    return Path(pymavlink.__file__).parent / "dialects" / "v20"


def xml_digest(xml: Path | None = None, include_dir: Path | None = None) -> str:
    """SHA-256 (hex) of the dialect XML and the pymavlink XML files it includes: what the module is generated from."""
    include_dir = stock_dir() if include_dir is None else include_dir
    digest = hashlib.sha256((XML if xml is None else xml).read_bytes())
    for name in INCLUDES:
        digest.update((include_dir / name).read_bytes())
    return digest.hexdigest()


def write_atomic(path: Path, data: bytes) -> None:
    """Write via a temporary file and rename: a process importing `path` at the same time sees old or new, whole."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)  # mkstemp's 0600 would hide the module from other users of an install
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def generate(out_path: Path, xml: Path | None = None, include_dir: Path | None = None,
             strict_units: bool = True) -> Path:
    """Run mavgen (wire protocol 2.0, Python 3, XML validated, units checked against MAVLink's list) on the dialect
    XML with pymavlink's common.xml and its includes from `include_dir`; write the module to `out_path`."""
    xml = XML if xml is None else xml
    include_dir = stock_dir() if include_dir is None else include_dir
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        shutil.copy(xml, work / "rssiloc.xml")
        for name in INCLUDES:
            shutil.copy(include_dir / name, work / name)
        opts = mavgen.Opts(str(work / MODULE_NAME), wire_protocol="2.0", language="Python3", validate=True,
                           strict_units=strict_units)
        chat = io.StringIO()  # mavgen chats on stdout (ours may carry JSON): kept for the error only
        with contextlib.redirect_stdout(chat), contextlib.redirect_stderr(chat):
            try:
                ok = mavgen.mavgen(opts, [str(work / "rssiloc.xml")])
            except SystemExit as exc:  # mavgen sys.exit()s with the reason when the XML fails validation
                print(exc.code, file=chat)
                ok = False
        if not ok:
            errors = [line for line in chat.getvalue().splitlines() if "ERROR" in line] or ["see mavgen's output"]
            raise DialectError(f"mavgen failed on {xml}: {errors[0].replace(str(work), '')}")
        out_path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(out_path, (work / f"{MODULE_NAME}.py").read_bytes())
    return out_path


def build(out_dir: Path | None = None, xml: Path | None = None) -> Path:
    """The packaged form: `out_dir/rssiloc_mavlink.py`, its `.sha256` (of the XML) and an `__init__.py`."""
    out_dir = OUT_DIR if out_dir is None else out_dir
    module = generate(out_dir / f"{MODULE_NAME}.py", xml)
    write_atomic(out_dir / f"{MODULE_NAME}.sha256", xml_digest(xml).encode())
    init = out_dir / "__init__.py"
    if not init.exists():
        write_atomic(init, b'"""Generated by mavlink_dialect.build(); not committed."""\n')
    return module


def is_stale(module_path: Path | None = None, hash_path: Path | None = None) -> bool:
    """True when the module is missing or was generated from another XML than the one on disk."""
    module_path = MODULE_PATH if module_path is None else module_path
    hash_path = HASH_PATH if hash_path is None else hash_path
    if not module_path.exists() or not hash_path.exists():
        return True
    return hash_path.read_text().strip() != xml_digest()


def _ensure_current() -> None:
    """The checkout's developer rule: a stale module is rebuilt where the checkout allows it, else a clear error."""
    if not CHECKOUT:
        if not MODULE_PATH.exists():
            raise DialectError(f"{MODULE_PATH} is missing: this rssiloc was installed without its MAVLink dialect "
                               "(reinstall it with pip, which builds the dialect)")
        return  # an installed package never writes; it was built from the XML it ships
    if not is_stale():
        return
    if not os.access(MODULE_PATH.parent if MODULE_PATH.parent.exists() else MODULE_PATH.parent.parent, os.W_OK):
        raise DialectError(f"{MODULE_PATH} is missing or older than {XML}: run `make setup` in the checkout")
    build(MODULE_PATH.parent)


def load() -> ModuleType:
    """The generated dialect module (in a source checkout, rebuilt first if missing or stale; see the module doc)."""
    global _module
    with _lock:
        if _module is not None:
            return _module
        _ensure_current()
        spec = importlib.util.spec_from_file_location(MODULE_NAME, MODULE_PATH)
        if spec is None or spec.loader is None:
            raise ImportError(f"cannot load {MODULE_PATH}")
        module = importlib.util.module_from_spec(spec)
        sys.modules[MODULE_NAME] = module
        spec.loader.exec_module(module)
        _module = module
        return module


def main() -> None:
    """`make setup`: (re)generate the checkout's module."""
    print(build())


if __name__ == "__main__":
    main()

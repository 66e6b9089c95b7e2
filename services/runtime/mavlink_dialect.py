"""The rssiloc MAVLink dialect: generated from `schemas/mavlink/rssiloc.xml` by pymavlink's mavgen.

Generated code is a build product (`make setup` runs `python -m rssiloc.services.runtime.mavlink_dialect`), never committed.
It is written to `services/runtime/_generated/` together with the SHA-256 of the XML it came from; `load()`
regenerates when the file is missing or stale, so a source checkout cannot run with a dialect that differs from
the XML (both ends of a link must use the identical XML, or CRC_EXTRA rejects every RSSI_SCAN).

Wire protocol 2.0 is required: with 1.0, message ids above 255 (RSSI_SCAN is 51000) are silently dropped.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import shutil
import sys
import tempfile
import threading
from pathlib import Path
from types import ModuleType

import pymavlink
from pymavlink.generator import mavgen

ROOT = Path(__file__).resolve().parents[2]
XML = ROOT / "schemas" / "mavlink" / "rssiloc.xml"
OUT_DIR = Path(__file__).resolve().parent / "_generated"
MODULE_PATH = OUT_DIR / "rssiloc_mavlink.py"
HASH_PATH = OUT_DIR / "rssiloc_mavlink.sha256"
INCLUDES = ("common.xml", "standard.xml", "minimal.xml")  # common includes standard includes minimal

_lock = threading.Lock()
_module: ModuleType | None = None


def _xml_digest() -> str:
    digest = hashlib.sha256(XML.read_bytes())
    for name in INCLUDES:
        digest.update((Path(pymavlink.__file__).parent / "dialects" / "v20" / name).read_bytes())
    return digest.hexdigest()


def generate(out_path: Path | None = None) -> Path:
    """Generate the Python dialect module from the XML (and pymavlink's common.xml); returns its path."""
    out_path = MODULE_PATH if out_path is None else out_path
    stock = Path(pymavlink.__file__).parent / "dialects" / "v20"
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        shutil.copy(XML, work / "rssiloc.xml")
        for name in INCLUDES:
            shutil.copy(stock / name, work / name)
        opts = mavgen.Opts(str(work / "rssiloc_mavlink"), wire_protocol="2.0", language="Python3", validate=True)
        with contextlib.redirect_stdout(sys.stderr):  # mavgen chats on stdout; ours may carry JSON
            ok = mavgen.mavgen(opts, [str(work / "rssiloc.xml")])
        if not ok:
            raise RuntimeError(f"mavgen failed on {XML}")
        out_path.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(work / "rssiloc_mavlink.py", out_path)
    (out_path.parent / "__init__.py").touch()
    HASH_PATH.write_text(_xml_digest())
    return out_path


def load() -> ModuleType:
    """The generated dialect module (regenerated first if missing or stale)."""
    global _module
    with _lock:
        if _module is not None:
            return _module
        if not MODULE_PATH.exists() or not HASH_PATH.exists() or HASH_PATH.read_text().strip() != _xml_digest():
            generate(MODULE_PATH)
        spec = importlib.util.spec_from_file_location("rssiloc_mavlink", MODULE_PATH)
        if spec is None or spec.loader is None:
            raise ImportError(f"cannot load {MODULE_PATH}")
        module = importlib.util.module_from_spec(spec)
        sys.modules["rssiloc_mavlink"] = module
        spec.loader.exec_module(module)
        _module = module
        return module


def main() -> None:
    print(generate())


if __name__ == "__main__":
    main()

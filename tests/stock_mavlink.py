"""A receiver/sender of the rssiloc dialect built the way another tool would build it: stock pymavlink's mavgen on
schemas/mavlink/rssiloc.xml (with pymavlink's own common/standard/minimal.xml), into a temporary directory —
neither the project's generated module nor its ingest. Tests that check the wire contract use this."""

from __future__ import annotations

import contextlib
import importlib.util
import shutil
import sys
from pathlib import Path
from types import ModuleType

import pymavlink
from pymavlink.generator import mavgen

REPO = Path(__file__).resolve().parents[1]


def build_stock_dialect(work: Path, name: str = "stock_rssiloc") -> ModuleType:
    """Generate (wire protocol 2.0) and import the dialect module `name` in directory `work`."""
    stock = Path(pymavlink.__file__).parent / "dialects" / "v20"
    shutil.copy(REPO / "schemas" / "mavlink" / "rssiloc.xml", work / "rssiloc.xml")
    for include in ("common.xml", "standard.xml", "minimal.xml"):
        shutil.copy(stock / include, work / include)
    opts = mavgen.Opts(str(work / name), wire_protocol="2.0", language="Python3", validate=True)
    with contextlib.redirect_stdout(sys.stderr):  # mavgen chats on stdout
        if not mavgen.mavgen(opts, [str(work / "rssiloc.xml")]):
            raise RuntimeError("mavgen failed on schemas/mavlink/rssiloc.xml")
    spec = importlib.util.spec_from_file_location(name, work / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module

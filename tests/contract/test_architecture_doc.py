"""docs/ARCHITECTURE.md names every module of schemas/ and services/ (issue 27): its module map is exactly what
scripts/module_map.py prints now, so a module added, moved or re-described without the page fails here (run the
script and paste its output under "## Modules")."""

from __future__ import annotations

import contextlib
import importlib.util
import io
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_the_module_map_is_current() -> None:
    spec = importlib.util.spec_from_file_location("module_map", REPO / "scripts" / "module_map.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        mod.main()
    doc = (REPO / "docs" / "ARCHITECTURE.md").read_text()
    assert doc.split("## Modules\n", 1)[1] == out.getvalue(), \
        "docs/ARCHITECTURE.md's module map is stale: .venv/bin/python scripts/module_map.py"
    assert len(mod.modules()) > 100  # every module: schemas/ and services/ hold well over a hundred

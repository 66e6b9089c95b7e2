"""Required fields are required for mypy (issue 13, item 3): msgspec.Struct is a dataclass_transform, so mypy checks
each message's constructor and immutability; the Meta constraints stay invisible to it (plain int/float/str)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

SNIPPET = '''
from rssiloc.schemas.messages import RssiSample, ServiceStatus

RssiSample()  # line 4: every required field missing
RssiSample(t_ns=1, vehicle="v1", channel=3, lat=40.8, lon=29.3, alt_m=150.0)  # line 5: rel_alt_m, rssi_dbm missing
ok = RssiSample(1, "v1", 3, 40.8, 29.3, 150.0, 100.0, -70.0)  # line 6: fine, optional attitude left out
ok.lat = 1.0  # line 7: frozen
RssiSample(1, "v1", "3", 40.8, 29.3, 150.0, 100.0, -70.0)  # line 8: a str for an int
ServiceStatus(1, "v1", "ingest", "i", {"a": 1}, version="0.1.0", extra=2)  # line 9: no such field
lat: float = ok.lat  # line 10: fine
'''


@pytest.mark.timeout(180)
def test_mypy_sees_required_fields_types_and_frozen(tmp_path: Path) -> None:
    # mypy does not follow setuptools' editable finder (rssiloc.schemas is the checkout's schemas/): a package tree
    # of links lets it find the real module, not an Any
    root = Path(__file__).resolve().parents[2]
    pkg = tmp_path / "path" / "rssiloc"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").symlink_to(root / "rssiloc" / "__init__.py")
    (pkg / "schemas").symlink_to(root / "schemas", target_is_directory=True)
    src = tmp_path / "snippet.py"
    src.write_text(SNIPPET)
    (tmp_path / "mypy.ini").write_text("[mypy]\n")  # not the project's: this snippet only
    out = subprocess.run([sys.executable, "-m", "mypy", "--no-incremental", "--config-file", str(tmp_path / "mypy.ini"),
                          "--follow-imports=silent", "--no-error-summary", "--hide-error-context", str(src)],
                         capture_output=True, text=True, cwd=tmp_path, timeout=170,
                         env={**os.environ, "MYPYPATH": str(tmp_path / "path")})
    assert "import-not-found" not in out.stdout, out.stdout
    lines = {int(m.group(1)): m.group(2) for m in re.finditer(r"snippet\.py:(\d+): error: (.*)", out.stdout)}
    assert set(lines) == {4, 5, 7, 8, 9}, out.stdout + out.stderr
    assert "Missing positional arguments" in lines[4] and '"t_ns"' in lines[4]
    assert '"rel_alt_m"' in lines[5] and '"rssi_dbm"' in lines[5]
    assert "read-only" in lines[7] or "frozen" in lines[7] or "Cannot assign" in lines[7], lines[7]
    assert "incompatible type" in lines[8]
    assert 'Unexpected keyword argument "extra"' in lines[9]

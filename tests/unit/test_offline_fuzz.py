"""Offline input fuzzed (hypothesis): whatever lines a CSV holds, the loader never raises, every line is
either a reading or a counted rejection, and every valid row among them is kept, in order."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rssiloc.services.offline.loaders import load

pytestmark = pytest.mark.timeout(120)
HEAD = "time_s,lat,lon,alt_m,channel,rssi_dbm"
Row = tuple[int, float, float, float, int, float]  # one VALID line's fields, in HEAD's order
GARBAGE = st.text(alphabet=st.sampled_from(list('0123456789.,-+eEnaNifINF "\'\x00\t;x\ufeff\u00e9')), max_size=60)
VALID = st.tuples(st.integers(0, 10**9), st.floats(-89.0, 89.0), st.floats(-179.0, 179.0), st.floats(0.0, 500.0),
                  st.integers(0, 255), st.floats(-120.0, 0.0)).filter(lambda r: (r[1], r[2]) != (0.0, 0.0))


@settings(max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(GARBAGE.map(lambda g: ("g", g)), VALID.map(lambda v: ("v", v))), max_size=40),
       st.booleans())
def test_any_lines_load_without_raising(lines: list[tuple[str, str | Row]], bom: bool) -> None:
    text = []
    valid_rssi = []
    for _, item in lines:
        if isinstance(item, tuple):  # a VALID row, else a GARBAGE line
            t, lat, lon, alt, ch, rssi = item
            text.append(f"{t},{lat!r},{lon!r},{alt!r},{ch},{rssi!r}")
            valid_rssi.append(rssi)
        else:
            text.append(str(item))
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "f.csv"
        p.write_bytes(("\n".join([HEAD, *text]) + "\n").encode("utf-8-sig" if bom else "utf-8"))
        loaded = load(p)
    cols = loaded.columns
    nonblank = sum(1 for line in text if line)
    counted = sum(v for k, v in loaded.rejected.items() if k != "bad_attitude")
    assert cols.n + counted == nonblank  # each line: a reading or a counted rejection (an empty line: neither)
    kept = list(cols.rssi_dbm)
    it = iter(kept)
    assert all(any(r == k for k in it) for r in valid_rssi), "every valid row kept, in order"

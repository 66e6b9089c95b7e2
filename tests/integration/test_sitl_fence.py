"""The fence as ArduPilot's own geofence (issue 24 item 1's second layer, issue 25 item 4): `rssiloc mavlink fence`
pushes the afar fence to ArduCopter SITL as fence mission items, reads it back equal, and enables it (FENCE_TYPE
polygon bit, FENCE_ACTION RTL, FENCE_ENABLE 1 confirmed by PARAM_VALUE). Skips without the SITL binary."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from rssiloc.services.runtime.geo.fence import load_fence
from rssiloc.services.runtime.geo.fence_items import EXCLUSION, INCLUSION, fence_items
from rssiloc.services.simulator.scenarios import fence_geojson
from tests.support.sitl import sitl

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]


def test_fence_items_are_the_rings_open_with_their_vertex_counts(tmp_path: Path) -> None:
    doc = fence_geojson("afar")
    ring = doc["geometry"]["coordinates"][0]  # type: ignore[index]
    hole = [[-78.6955, 35.7280], [-78.6950, 35.7280], [-78.6950, 35.7284], [-78.6955, 35.7280]]
    path = tmp_path / "f.geojson"
    path.write_text(json.dumps({"type": "Polygon", "coordinates": [ring, hole]}))
    items = fence_items(load_fence(path))
    n_out, n_hole = len(ring) - 1, len(hole) - 1
    assert [i.command for i in items] == [INCLUSION] * n_out + [EXCLUSION] * n_hole
    assert {i.vertices for i in items[:n_out]} == {n_out} and {i.vertices for i in items[n_out:]} == {n_hole}
    assert (items[0].lat_e7, items[0].lon_e7) == (round(ring[0][1] * 1e7), round(ring[0][0] * 1e7))


def test_fence_pushed_to_arducopter_reads_back_equal(tmp_path: Path) -> None:
    fence = tmp_path / "afar.geojson"
    fence.write_text(json.dumps(fence_geojson("afar")))
    with sitl(tmp_path / "sitl") as ap:
        out = subprocess.run([sys.executable, "-m", "rssiloc", "mavlink", "fence", "--mavlink",
                              f"tcp:127.0.0.1:{ap.port}", "--fence", str(fence), "--json"],
                             capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr + ap.log()[-2000:]
    got = json.loads(out.stdout)
    assert got["equal"] and got["pushed"] == got["read_back"] == len(fence_items(load_fence(fence)))
    assert got["params"]["FENCE_ENABLE"] == 1 and got["params"]["FENCE_ACTION"] == 1
    assert int(got["params"]["FENCE_TYPE"]) & 4


@pytest.mark.parametrize(("flags", "rc", "says"), [
    (["--mavlink", "tcp:127.0.0.1:1"], 1, "cannot open --mavlink tcp:127.0.0.1:1"),  # nothing listens there
    (["--mavlink", "nonsense:xyz"], 1, "cannot open --mavlink nonsense:xyz"),
    (["--mavlink", "tcp:127.0.0.1:1", "--timeout-s", "-1"], 2, "--timeout-s"),
], ids=["refused", "garbled", "bad-timeout"])
def test_a_link_that_cannot_be_used_is_one_line_not_a_traceback(flags: list[str], rc: int, says: str,
                                                                 tmp_path: Path) -> None:
    fence = tmp_path / "afar.geojson"
    fence.write_text(json.dumps(fence_geojson("afar")))
    out = subprocess.run([sys.executable, "-m", "rssiloc", "mavlink", "fence", "--fence", str(fence), *flags],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == rc and says in out.stderr and "Traceback" not in out.stderr, out.stderr

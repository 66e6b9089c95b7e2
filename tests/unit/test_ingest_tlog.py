"""Real ArduPilot telemetry (excerpts in tests/data): no error, positions taken, pre-fix 0/0 dropped and counted."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from rssiloc.schemas.messages import VehiclePosition
from rssiloc.services.ingest.decoder import Decoder
from rssiloc.services.ingest.reader import MessageReader
from rssiloc.services.ingest.sources import TlogSource
from rssiloc.services.runtime.bus.counters import Counters

DATA = Path(__file__).resolve().parents[1] / "data"


def convert(name: str) -> tuple[list[VehiclePosition], Counters]:
    counters = Counters(logging.getLogger("test"))
    reader, decoder = MessageReader(counters), Decoder(counters, position_rate_hz=0)
    source = TlogSource(str(DATA / name), "asfast", lambda d: counters.reject("garbage", d))
    positions: list[VehiclePosition] = []
    while (chunks := source.read(0.1)) is not None:
        for chunk in chunks:
            for msg in reader.unit(chunk):
                positions += [m for _, m in decoder.on_message(msg) if isinstance(m, VehiclePosition)]
    decoder.finish()
    return positions, counters


@pytest.mark.parametrize(("name", "frames", "published", "rejected"), [
    ("sunsun24_prefix.tlog", 3147, 29, {"rejected_null_island": 22}),
    ("winddrone_prefix.tlog", 2998, 86, {"rejected_null_island": 1}),
    ("vtol_repeat.tlog", 2740, 47, {"rejected_time_backwards": 3}),
])
def test_tlog_excerpts(name: str, frames: int, published: int, rejected: dict[str, int]) -> None:
    positions, counters = convert(name)
    snap = counters.snapshot()
    assert snap["frames"] == frames
    assert {k: v for k, v in snap.items() if k.startswith("rejected_")} == rejected
    assert len(positions) == published == snap["positions"]
    times = [p.t_ns for p in positions]
    assert times == sorted(times) and len(set(times)) == len(times)
    assert all(abs(p.lat) > 1 and abs(p.lon) > 1 for p in positions)
    assert all(p.vehicle == "v1" for p in positions)


def test_sunsun24_first_fix_maps_to_its_system_time() -> None:
    positions, _ = convert("sunsun24_prefix.tlog")
    # SYSTEM_TIME 1686054336056754 us at boot 8085 ms, and the first valid fix is at boot 8085 ms
    assert positions[0].t_ns == 1686054336056754 * 1000
    assert (positions[0].lat, positions[0].lon) == (-35.3632621, 149.1652374)

"""The simulator's refactors change no number: seeded flights match what they were before `fly()` was split into
guidance functions, the per-step record replaced the numbered columns and the MAVLink took the dialect's enum
constants. Compared within tolerances (tests/support/pinned.py), not by exact hashes, which differ
across CPUs. A change of the physics must re-pin on purpose (RSSILOC_REPIN=1), saying why."""

from __future__ import annotations

import dataclasses
import io
import json
import struct
import threading
from collections import defaultdict
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from rssiloc.services.simulator.api import SimResult, simulate
from rssiloc.services.simulator.mavlink_out import Encoders, send
from tests.support.pinned import check_pinned

TRAJECTORY_FIELDS = ("t", "x", "y", "h", "ve", "vn", "vu", "airspeed", "yaw", "yaw_rate", "roll", "pitch", "mode",
                     "leg", "airborne")
# scenario, seed, duration: the flights pinned (each has its file in tests/data/pinned/)
PINNED = [
    ("demo", 3, None),  # take-off, first loiter, survey, landing: every leg type
    ("gtu-sim", 1, 900.0),  # cut by the duration: the early trip home
    ("line", 2, 600.0),
    ("konya", 4, 400.0),
]
RTOL, ATOL = 1e-7, 1e-6  # seeded physics in float64: only the last bits may differ between CPUs


def arrays_of(sim: SimResult) -> dict[str, Any]:
    """Every array of the flight by part and name, the first loiter's times and the truth file's numbers."""
    out: dict[str, Any] = {}
    for part_name, part in (("scans", sim.scans), ("fixes", sim.fixes), ("attitude", sim.attitude)):
        for f in dataclasses.fields(part):
            out[f"{part_name}.{f.name}"] = np.asarray(getattr(part, f.name), dtype=float)
    for name in TRAJECTORY_FIELDS:
        out[f"trajectory.{name}"] = np.asarray(getattr(sim.trajectory, name), dtype=float)
    out["first_loiter_t"] = list(sim.trajectory.first_loiter_t)
    truth = json.loads(json.dumps(sim.truth))
    out["truth.numbers"] = [float(v) for v in _numbers(truth)]
    out["truth.text"] = [json.dumps(_labels(truth), sort_keys=True)]
    return out


def _numbers(obj: Any) -> list[float]:
    if isinstance(obj, bool):
        return [float(obj)]
    if isinstance(obj, int | float):
        return [float(obj)]
    if isinstance(obj, dict):
        return [x for k in sorted(obj) for x in _numbers(obj[k])]
    if isinstance(obj, list):
        return [x for v in obj for x in _numbers(v)]
    return []


def _labels(obj: Any) -> Any:
    """The truth's structure and strings, numbers replaced by their type."""
    if isinstance(obj, dict):
        return {k: _labels(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_labels(v) for v in obj]
    return obj if isinstance(obj, str) or obj is None else type(obj).__name__


@pytest.mark.timeout(60)
@pytest.mark.parametrize(("scenario", "seed", "duration"), PINNED)
def test_seeded_flight_is_unchanged(scenario: str, seed: int, duration: float | None) -> None:
    sim = simulate(scenario, seed, duration)
    check_pinned(f"sim_{scenario}_{seed}", arrays_of(sim), RTOL, ATOL)


def decoded_fields(tlog: bytes) -> dict[str, npt.NDArray[np.float64] | list[str | None]]:
    """Every frame of a tlog (8-byte big-endian µs time + frame) decoded with the dialect: the times, per message
    type its count and each numeric field as an array (text and byte fields as labels)."""
    mav = mavlink_dialect.load().MAVLink(None)
    cols: dict[str, list[Any]] = defaultdict(list)
    pos = 0
    while pos < len(tlog):
        cols["tlog.t_us"].append(float(struct.unpack_from(">Q", tlog, pos)[0]))
        start = pos + 8
        assert tlog[start] == 0xFD, f"no MAVLink 2 frame at byte {start}"
        # header 10 + payload + CRC 2, + 13 when the incompat flags say signed
        end = start + 12 + tlog[start + 1] + (13 if tlog[start + 2] & 0x01 else 0)
        m = mav.decode(bytearray(tlog[start:end]))
        pos = end
        kind = m.get_type()
        cols[f"{kind}.count"].append(1.0)
        for field in m.get_fieldnames():
            v = getattr(m, field)
            if isinstance(v, str | bytes | bytearray):
                cols[f"{kind}.{field}"].append(v if isinstance(v, str) else bytes(v).hex())
            elif isinstance(v, list):
                cols[f"{kind}.{field}"].extend(float(x) for x in v)
            else:
                cols[f"{kind}.{field}"].append(float(v))
    return {k: (v if v and isinstance(v[0], str) else np.asarray(v, dtype=float)) for k, v in cols.items()}


@pytest.mark.timeout(60)
def test_demo_mavlink_stream_is_unchanged() -> None:
    """The demo flight's every MAVLink frame decoded field by field: counts exact, integers within one unit of the
    pin (a float rounded to the wire's integer may land one unit over on another CPU)."""
    buf = io.BytesIO()
    stats = send(simulate("demo", 3), None, buf, Encoders(), threading.Event(), speed=None)
    assert stats.frames > 1000
    check_pinned("sim_demo_3_mavlink", decoded_fields(buf.getvalue()), rtol=1e-6, atol=1.0)

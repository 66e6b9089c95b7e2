"""The simulator's refactors change no number: seeded flights hash to the values computed before `fly()` was split
into guidance functions, the per-step record replaced the numbered columns and the MAVLink took the dialect's enum
constants (issue 13 item 6). A change of the physics must update these on purpose, saying why."""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import threading

import numpy as np
import pytest

from rssiloc.services.simulator.api import SimResult, simulate
from rssiloc.services.simulator.mavlink_out import Encoders, send

TRAJECTORY_FIELDS = ("t", "x", "y", "h", "ve", "vn", "vu", "airspeed", "yaw", "yaw_rate", "roll", "pitch", "mode",
                     "leg", "airborne")
# computed on commit 5663662 (before the refactor): scenario, seed, duration -> digest of every array + truth JSON
PINNED = {
    ("demo", 3, None): "827d9950f20c584f",  # take-off, first loiter, survey, landing: every leg type
    ("gtu-sim", 1, 900.0): "12a18ffe4c25537d",  # cut by the duration: the early trip home
    ("line", 2, 600.0): "4ffbf75e6f12c821",
    ("konya", 4, 400.0): "d3d022044a88563b",
}
DEMO_TLOG = "f4f3b5fa03e0163c"  # the demo flight's every MAVLink frame, byte for byte


def arrays_digest(sim: SimResult) -> str:
    h = hashlib.sha256()
    for part in (sim.scans, sim.fixes, sim.attitude):
        for f in dataclasses.fields(part):
            a = np.ascontiguousarray(getattr(part, f.name))
            h.update(f.name.encode())
            h.update(a.dtype.str.encode())
            h.update(a.tobytes())
    tr = sim.trajectory
    for name in TRAJECTORY_FIELDS:
        a = np.ascontiguousarray(getattr(tr, name))
        h.update(name.encode())
        h.update(a.dtype.str.encode())
        h.update(a.tobytes())
    h.update(repr(tr.first_loiter_t).encode())
    h.update(json.dumps(sim.truth, indent=1).encode())  # the --truth file's exact text
    return h.hexdigest()[:16]


@pytest.mark.timeout(60)
@pytest.mark.parametrize(("scenario", "seed", "duration"), list(PINNED))
def test_seeded_flight_is_bit_identical(scenario: str, seed: int, duration: float | None) -> None:
    sim = simulate(scenario, seed, duration)
    assert arrays_digest(sim) == PINNED[(scenario, seed, duration)]


@pytest.mark.timeout(60)
def test_demo_mavlink_stream_is_byte_identical() -> None:
    buf = io.BytesIO()
    stats = send(simulate("demo", 3), None, buf, Encoders(), threading.Event(), speed=None)
    assert stats.frames > 1000
    assert hashlib.sha256(buf.getvalue()).hexdigest()[:16] == DEMO_TLOG

"""Load, small: 10 simulated vehicles x 4 channels x 100 s at 1 Hz (10x accelerated) through one router into one
GCS estimator, on loopback (no namespaces: this is the router's and the estimator's load, not the radio's).
The full 50 x 4 x 300 s run is `python -m bench.bench_load`."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.bench_load import run_load

pytestmark = [pytest.mark.integration]

VEHICLES, CHANNELS, SECONDS = 10, 4, 100


@pytest.mark.timeout(110)
def test_fleet_load_loses_no_sample(tmp_path: Path) -> None:
    res = run_load(VEHICLES, CHANNELS, SECONDS, method="svd", procs=2, speed=10.0, log_dir=tmp_path, stall_s=20.0)
    total = VEHICLES * CHANNELS * SECONDS
    assert res.total == total
    assert res.received == total, f"the router delivered {res.received} of {total} to the observer"
    assert res.estimator_samples == total, f"the estimator counted {res.estimator_samples} of {total}"
    # every channel's 100 samples make 2 iterations of 50: one svd estimate each
    assert len(res.compute_ms) == VEHICLES * CHANNELS * (SECONDS // 50)
    assert res.router_throughput > 0

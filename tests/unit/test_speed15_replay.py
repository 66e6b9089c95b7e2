"""Every iteration offline (issue 14): `Estimator.finish(all_iterations=True)` and `rssiloc estimate --all-iterations`
give exactly the estimates the live engine published, one per --every samples, on a flight dense enough that ml
merges readings at one place (ml/dedup.merge_places: a pure function of the samples, so live and replay agree)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest

from rssiloc.schemas.messages import Estimate, RssiSample
from rssiloc.services.estimator.engine import EngineConfig, Estimator, FixedCalibration
from rssiloc.services.offline import estimate as offline
from rssiloc.services.offline.loaders import load
from tests.support.synthetic import flight

EVERY = 100


def fields(e: Estimate) -> dict[str, Any]:
    # as JSON gives it back (nested messages as objects, tuples as lists)
    return {k: v for k, v in json.loads(msgspec.json.encode(e)).items() if k != "compute_ms"}


def dense_samples() -> list[RssiSample]:
    # 800 readings over a 2 km lawnmower: 2.5 m apart, so 4 dB readings 100 m up merge in 5 m cells
    return flight(40.80, 29.36, n=800, sigma_db=4.0, seed=3, side_m=250.0).samples(attitude=True)


def live(samples: list[RssiSample], config: EngineConfig) -> list[Estimate]:
    eng = Estimator(config)
    return [e for s in samples for e in eng.on_sample(s).estimates]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("fixed", [None, FixedCalibration(-40.0, 100.0, 2.0)])
def test_all_iterations_offline_equal_live(fixed: FixedCalibration | None) -> None:
    samples = dense_samples()
    config = EngineConfig(methods=("ml", "svd"), every=EVERY, fixed=fixed)
    want = live(samples, config)
    eng = Estimator(config)
    cols = {k: np.array([getattr(s, k) for s in samples]) for k in ("t_ns", "lat", "lon", "rel_alt_m", "rssi_dbm")}
    att = np.radians(np.array([[s.roll_deg, s.pitch_deg, s.yaw_deg] for s in samples], dtype=float))
    eng.extend("1", 0, cols["t_ns"], cols["lat"], cols["lon"], cols["rel_alt_m"], cols["rssi_dbm"], att)
    got = eng.finish(all_iterations=True).estimates
    assert [fields(e) for e in got] == [fields(e) for e in want]
    assert [e.n_samples for e in got if e.method == "ml"] == list(range(EVERY, 801, EVERY))
    assert {e.method for e in want} == ({"ml"} if fixed is None else {"ml", "svd"})  # svd waits for a calibration
    # ml merged readings at one place (fewer readings fitted than samples), so the check covers the merge
    ml = [e for e in want if e.method == "ml"]
    assert ml[-1].n_nodes < 500, ml[-1].n_nodes


@pytest.mark.timeout(120)
def test_the_cli_gives_every_iteration_as_live(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "f.csv"
    lines = ["time_s,lat,lon,alt_m,channel,rssi_dbm,roll_deg,pitch_deg,yaw_deg"]
    for s in dense_samples():
        lines.append(f"{s.t_ns / 1e9:.3f},{s.lat:.9f},{s.lon:.9f},{s.rel_alt_m:.2f},0,{s.rssi_dbm:.3f},"
                     f"{s.roll_deg:.3f},{s.pitch_deg:.3f},{s.yaw_deg:.3f}")
    path.write_text("\n".join(lines) + "\n")
    assert offline.main([str(path), "--json", "--all-iterations", "--every", str(EVERY)]) == 0
    got = json.loads(capsys.readouterr().out)["estimates"]
    want = live(load(path).columns.samples(), EngineConfig(site="offline", methods=("ml",), every=EVERY))
    assert len(got) == len(want) == 8
    for g, w in zip(got, want, strict=True):
        assert {k: v for k, v in g.items() if k != "compute_ms"} == {
            k: v for k, v in fields(w).items() if k != "site"}
    # without the flag: the last iteration only, the same estimate
    assert offline.main([str(path), "--json", "--every", str(EVERY)]) == 0
    (last,) = json.loads(capsys.readouterr().out)["estimates"]
    assert {k: v for k, v in last.items() if k != "compute_ms"} == {
        k: v for k, v in got[-1].items() if k != "compute_ms"}

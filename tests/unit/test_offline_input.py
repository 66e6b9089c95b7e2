"""Offline input: one bad row never refuses a file, a method that cannot run says why, flags are finite,
the exit status says whether an estimate was made, and the bulk offline path equals the live one."""

from __future__ import annotations

import json
from pathlib import Path

import msgspec
import numpy as np
import pytest

from rssiloc.schemas.messages import Estimate
from rssiloc.services.estimator import ml
from rssiloc.services.estimator.engine import MIN_SHORT_TRACK, Beacon, EngineConfig, Estimator, FixedCalibration
from rssiloc.services.offline import estimate as offline
from rssiloc.services.offline.loaders import MAX_ROW_CHARS, Columns, Loaded, load
from rssiloc.services.runtime.geo.frame import geodesic_distance_m
from tests.support.synthetic import circle_xy, flight

pytestmark = pytest.mark.timeout(120)
TX = (40.806, 29.359)
HEAD = "time_s,lat,lon,alt_m,channel,rssi_dbm"


def rows(n: int = 400, channel: int = 0, sigma_db: float = 2.0, seed: int = 0) -> list[str]:
    f = flight(*TX, n=n, sigma_db=sigma_db, seed=seed)
    return [f"{t / 1e9:.3f},{a:.8f},{o:.8f},{h:.2f},{channel},{r:.2f}"
            for t, a, o, h, r in zip(f.t_ns, f.lat, f.lon, f.rel_alt_m, f.rssi_dbm, strict=True)]


def run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, dict, str]:
    code = offline.main([*argv, "--json"])
    out, err = capsys.readouterr()
    return code, json.loads(out) if out.strip() else {}, err


def error_m(e: dict) -> float:
    return float(geodesic_distance_m(e["lat"], e["lon"], *TX))


def test_a_first_row_at_the_pole_does_not_refuse_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "pole.csv"
    p.write_text("\n".join([HEAD, "1714553999.0,90.0,29.0,100,0,-60", *rows()]) + "\n")
    code, doc, err = run_json(capsys, str(p))
    assert code == 0, err
    (e,) = doc["estimates"]
    assert error_m(e) < 15.0 and e["n_samples"] == 400
    assert doc["rejected"] == {"polar": 1} and "polar 1" in err


def test_a_south_pole_row_mid_file_loses_no_method(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    body = rows()
    body[200:200] = [body[200].split(",")[0] + ",-90.0,29.0,100,0,-60"]
    p = tmp_path / "mid.csv"
    p.write_text("\n".join([HEAD, *body]) + "\n")
    code, doc, err = run_json(capsys, str(p), "--method", "ml,svd")
    assert code == 0, err
    got = {e["method"]: e for e in doc["estimates"]}
    assert set(got) == {"ml", "svd"} and doc["skipped"] == []
    assert all(e["n_samples"] == 400 for e in got.values())  # the last iteration, not an earlier one
    assert doc["rejected"] == {"polar": 1}


def test_oversize_field_is_one_skipped_row(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    body = rows()
    body[10] = body[10] + "," + "x" * (MAX_ROW_CHARS + 10)
    body[20] = body[20].replace(",0,", ',"' + "y" * 200_000 + '",', 1)  # a quoted field of 200k characters
    p = tmp_path / "big.csv"
    p.write_text("\n".join([HEAD, *body]) + "\n")
    code, doc, err = run_json(capsys, str(p))
    assert code == 0, err
    assert doc["rejected"] == {"oversize": 2}
    assert doc["estimates"][0]["n_samples"] == 350  # 398 readings: the last complete iteration of 50


def test_utf8_bom_is_accepted(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "bom.csv"
    p.write_bytes(("\n".join([HEAD, *rows()]) + "\n").encode("utf-8-sig"))
    code, doc, err = run_json(capsys, str(p))
    assert code == 0, err
    assert doc["rejected"] == {} and error_m(doc["estimates"][0]) < 15.0


def test_garbage_rows_of_every_kind_are_counted_not_raised(tmp_path: Path) -> None:
    body = rows()
    body[5:5] = ["1714554100.0,NaN,18.9,100,0,-60", "1714554100.0,0,0,100,0,-60", "1714554100.0,40.8,29.3,100,0,-250",
                 "only,three,cols", "1714554100.0,40.8,29.3,100,0,1e999", "5e18,40.8,29.3,100,0,-60",
                 "1714554100.0,40.8,29.3,100,999,-60", "\x00\x00,\x00", "", "1714554100.0,89.95,29.3,100,0,-60"]
    p = tmp_path / "g.csv"
    p.write_text("\n".join([HEAD, *body]) + "\n")
    loaded = load(p)
    assert loaded.columns.n == 400
    assert dict(loaded.rejected) == {"not_finite": 2, "null_island": 1, "out_of_range": 3, "unparsable": 2,
                                     "polar": 1}


def test_a_method_that_cannot_run_says_why(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    x = np.linspace(-1500.0, 1500.0, 300)
    f = flight(*TX, xy=(x, np.full(x.size, 300.0)), sigma_db=1.0)  # one straight leg: svd cannot tell the side
    p = tmp_path / "line.csv"
    p.write_text("\n".join([HEAD] + [f"{t / 1e9:.1f},{a:.8f},{o:.8f},100,0,{r:.2f}" for t, a, o, r in
                                     zip(f.t_ns, f.lat, f.lon, f.rssi_dbm, strict=True)]) + "\n")
    code, doc, err = run_json(capsys, str(p), "--method", "ml,svd", "--p0", "-40", "--d0", "100", "--n", "2")
    assert code == 0
    assert [e["method"] for e in doc["estimates"]] == ["ml"]
    (sk,) = doc["skipped"]
    assert (sk["channel"], sk["method"]) == (0, "svd") and "line" in sk["reason"]
    assert "no svd estimate for channel 0: the samples lie on a line" in err


def test_no_estimate_exits_1_with_the_reason(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "short.csv"
    p.write_text("\n".join([HEAD, *rows()[:MIN_SHORT_TRACK - 1]]) + "\n")  # a shorter file uses all its readings
    code, doc, _err = run_json(capsys, str(p), "--method", "ml,svd")
    assert code == 1
    assert doc["estimates"] == []
    assert {s["method"] for s in doc["skipped"]} == {"ml", "svd"}
    assert all(f"fewer than {MIN_SHORT_TRACK}" in s["reason"] for s in doc["skipped"])
    empty = tmp_path / "empty.csv"
    empty.write_text(HEAD + "\n1,2\n")
    assert offline.main([str(empty)]) == 1
    assert "no usable samples" in capsys.readouterr().err
    assert offline.main([str(tmp_path / "absent.csv")]) == 2


def test_paper_above_its_limit_is_skipped_with_the_reason(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(offline, "PAPER_MAX_SAMPLES", 300)
    p = tmp_path / "two.csv"
    p.write_text("\n".join([HEAD, *rows(400, 0), *rows(250, 1)]) + "\n")
    code, doc, _err = run_json(capsys, str(p), "--method", "ml,paper", "--p0", "-40", "--d0", "100", "--n", "2")
    assert code == 0
    assert {(e["channel"], e["method"]) for e in doc["estimates"]} == {(0, "ml"), (1, "ml"), (1, "paper")}
    (sk,) = doc["skipped"]
    assert (sk["channel"], sk["method"]) == (0, "paper") and "limit" in sk["reason"]


@pytest.mark.parametrize("flag", [["--p0", "nan"], ["--d0", "inf"], ["--n", "nan"], ["--n-prior", "nan"],
                                  ["--m-a", "inf"], ["--m-a", "0"], ["--tx-height", "nan"], ["--every", "0"],
                                  ["--beacon", "1,nan,29"], ["--beacon", "1,40,29,inf"], ["--beacon", "1,90,29"],
                                  ["--fuse", "a/b"], ["--p0", "1e400"], ["--n", "0.1"]])
def test_non_finite_or_out_of_range_flags_exit_2_in_one_line(flag: list[str], tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "f.csv"
    p.write_text("\n".join([HEAD, *rows(60)]) + "\n")
    with pytest.raises(SystemExit) as exc:
        offline.main([str(p), *flag])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"rssiloc estimate: error: argument {flag[0]}: ")


def _last_live(config: EngineConfig, samples: list, cals: tuple = ()) -> dict:
    eng = Estimator(config)
    for c in cals:
        eng.on_calibration(c)
    last = {}
    for s in samples:
        for e in eng.on_sample(s).estimates:
            last[(e.vehicle, e.channel, e.method)] = e
    return last


def _strip(e: Estimate) -> dict:
    d = msgspec.structs.asdict(e)
    d.pop("compute_ms")
    return d


@pytest.mark.parametrize("case", ["fixed", "beacon", "none", "fuse"])
def test_offline_bulk_path_equals_the_live_engine(case: str) -> None:
    f = flight(*TX, n=450, sigma_db=3.0, seed=4)
    samples = [s for ch in (0, 2) for s in f.samples(vehicle="v1", channel=ch)]
    if case == "fuse":  # a second vehicle, its readings interleaved with the first's
        g = flight(*TX, n=300, sigma_db=3.0, seed=6, offset_m=(-200.0, 150.0))
        samples += [msgspec.structs.replace(s, t_ns=s.t_ns + 500_000_000) for s in g.samples(vehicle="v2")]
    samples.sort(key=lambda s: s.t_ns)
    config = EngineConfig(methods=("ml", "svd", "paper", "paper-rms"), every=50,
                          fixed=None if case in ("beacon", "none") else FixedCalibration(-40.0, 100.0, 2.0),
                          fuse="grp" if case == "fuse" else None)
    if case == "beacon":  # a loiter over a beacon on channel 5 first, then the survey
        cx, cy = circle_xy(240, 250.0, turns=3.0)
        lo = flight(*TX, xy=(cx, cy), offset_m=(0.0, 0.0), n_exp=2.2, sigma_db=1.0, seed=5)
        beacon = [msgspec.structs.replace(s, t_ns=s.t_ns - 10**12) for s in lo.samples(vehicle="v1", channel=5)]
        samples = beacon + samples
        config = EngineConfig(methods=config.methods, every=50, beacon=Beacon(5, *TX))
    live = _last_live(config, samples)
    assert live, "the live engine gave estimates"
    cols = Columns.from_samples(samples)
    got = offline.estimate_loaded(Loaded(columns=cols), config)
    bulk = {(e.vehicle, e.channel, e.method): e for e in got.estimates}
    if case == "none":  # offline self-calibrates svd and paper; live (no calibration) runs ml alone
        bulk = {k: v for k, v in bulk.items() if k[2] == "ml"}
    assert set(bulk) == set(live)
    for k, e in live.items():
        assert _strip(bulk[k]) == _strip(e), k


def test_ml_fits_a_bounded_number_of_samples() -> None:
    f = flight(*TX, n=3000, sigma_db=4.0, seed=2)
    from rssiloc.services.runtime.geo.frame import LocalFrame

    x, y = LocalFrame(*TX).to_local(f.lat, f.lon)
    whole = ml.ml_estimate(ml.Readings(x, y, f.rel_alt_m, f.rssi_dbm, sample_interval_s=1.0), ml.weak_prior())
    rd = ml.Readings(x, y, f.rel_alt_m, f.rssi_dbm, sample_interval_s=1.0)
    thin = ml.ml_estimate(rd, ml.weak_prior(), ml.FitOptions(max_samples=1000))
    assert thin.n_used <= 1000 < whole.n_used
    assert np.hypot(thin.x - whole.x, thin.y - whole.y) < 2 * whole.radius95_m
    # the start grid on a subset: the same fit
    sub = ml.ml_estimate(rd, ml.weak_prior(), ml.FitOptions(max_samples=10**9, grid_max_samples=500))
    assert np.hypot(sub.x - whole.x, sub.y - whole.y) < 0.01


def test_a_recording_whose_first_sample_is_at_the_pole_still_estimates(tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    from rssiloc.schemas import keys
    from rssiloc.schemas.messages import RssiSample
    from rssiloc.schemas.validation import encode
    from rssiloc.services.recorder.mcap_sink import McapSink

    f = flight(*TX, n=400, sigma_db=2.0)
    samples = [RssiSample(int(f.t_ns[0]) - 10**9, "v1", 0, 90.0, 0.0, 150.0, 100.0, -60.0), *f.samples("v1")]
    path = tmp_path / "pole.mcap"
    with McapSink(path) as sink:
        for i, s in enumerate(samples):
            sink.write(keys.rssi("v1", 0), "application/json;RssiSample", encode(s), i + 1)
    code, doc, err = run_json(capsys, str(path))
    assert code == 0, err
    assert doc["rejected"] == {"polar": 1} and doc["estimates"][0]["n_samples"] == 400
    assert error_m(doc["estimates"][0]) < 15.0


@pytest.mark.parametrize("case", ["one_wild_fix", "starts_wild", "moves_away", "moves_and_back"])
def test_offline_bulk_path_applies_the_far_from_track_rule_as_live(case: str) -> None:
    from rssiloc.services.estimator.engine import RESTART_AFTER, Rejected

    f = flight(*TX, n=400, sigma_db=3.0, seed=7)
    good = f.samples(vehicle="v1")
    far = flight(TX[0] + 3.0, TX[1], n=80, sigma_db=3.0, seed=8).samples(vehicle="v1")  # 330 km north
    if case == "one_wild_fix":
        samples = good[:100] + far[:1] + good[100:]
    elif case == "starts_wild":
        samples = far[:1] + good
    elif case == "moves_away":
        samples = good[:200] + far[:RESTART_AFTER + 60]
    else:
        samples = good[:120] + far[:RESTART_AFTER + 2] + good[120:] + far[:3] + good[:5]
    samples = [msgspec.structs.replace(s, t_ns=good[0].t_ns + i * 10**9) for i, s in enumerate(samples)]
    config = EngineConfig(methods=("ml", "svd"), every=50, fixed=FixedCalibration(-40.0, 100.0, 2.0))
    live_eng = Estimator(config)
    live, live_rejected = {}, 0
    for s in samples:
        try:
            for e in live_eng.on_sample(s).estimates:
                live[(e.vehicle, e.channel, e.method)] = e
        except Rejected:
            live_rejected += 1
    got = offline.estimate_loaded(Loaded(columns=Columns.from_samples(samples)), config)
    bulk = {(e.vehicle, e.channel, e.method): e for e in got.estimates}
    assert set(bulk) == set(live) and live
    for k, e in live.items():
        assert _strip(bulk[k]) == _strip(e), k
    assert got.rejected.get("far_from_track", 0) == live_rejected

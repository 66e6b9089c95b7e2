"""Flight-log tracks (services/offline/tracks.py) read from real logs (tests/data/README.md): an ArduCopter SITL
DataFlash log and two PX4 ULogs, checked against the libraries that own the formats read another way; and bad
files give a clear ValueError, never another exception."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink import DFReader
from pyulog import ULog
from scipy.spatial.transform import Rotation

from rssiloc.services.offline.tracks import load_track
from rssiloc.services.runtime.geo.frame import LocalFrame

DATA = Path(__file__).resolve().parents[1] / "data"
BIN = DATA / "sitl_copter_lawnmower.bin"
ULG_NEW = DATA / "px4_sitl_events_track.ulg"
ULG_OLD = DATA / "px4_small_track.ulg"


def test_dataflash_track_is_the_ekf_position_on_gps_time() -> None:
    tr = load_track(BIN)
    assert tr.clock == "GPS time (UTC)"
    start = datetime.fromtimestamp(tr.t_s[0], UTC)
    assert start.date().isoformat() == "2026-12-24" and 440 < tr.t_s[-1] - tr.t_s[0] < 470  # the SITL flight
    df = DFReader.DFReader_binary(str(BIN))
    try:
        pos = [m for m in iter(df.recv_msg, None) if m.get_type() == "POS"]
    finally:
        df.data_map.close()
        df.filehandle.close()
    assert tr.t_s.size == len(pos)
    np.testing.assert_allclose(tr.lat, [m.Lat for m in pos])
    np.testing.assert_allclose(tr.rel_alt_m, [m.RelHomeAlt for m in pos])
    x, y = LocalFrame.centred_on(tr.lat, tr.lon).to_local(tr.lat, tr.lon)
    assert 495 < np.ptp(x) < 530 and 395 < np.ptp(y) < 430  # the 500 x 400 m lawnmower
    assert 38 < tr.rel_alt_m.max() < 42
    assert tr.att_t_s.size > 2000 and np.all(np.diff(tr.att_t_s) > 0)


def test_ulog_track_moves_the_boot_clock_to_utc_and_turns_quaternions_into_euler() -> None:
    tr = load_track(ULG_NEW)
    topics = {d.name: d.data for d in ULog(str(ULG_NEW)).data_list if d.multi_id == 0}
    gps, gp, att = topics["vehicle_gps_position"], topics["vehicle_global_position"], topics["vehicle_attitude"]
    offset = np.median(gps["time_utc_usec"][gps["time_utc_usec"] > 0] - gps["timestamp"][gps["time_utc_usec"] > 0])
    np.testing.assert_allclose(tr.t_s, (gp["timestamp"] + offset) * 1e-6)
    np.testing.assert_allclose(tr.lat, gp["lat"])
    assert tr.clock == "GPS time (UTC)" and datetime.fromtimestamp(tr.t_s[0], UTC).year == 2024
    q = np.column_stack([att[f"q[{k}]"] for k in (1, 2, 3, 0)])  # scipy: x, y, z, w
    yaw_pitch_roll = Rotation.from_quat(q).as_euler("ZYX", degrees=True)
    np.testing.assert_allclose(tr.attitude_deg[:, 0], yaw_pitch_roll[:, 2], atol=1e-6)
    np.testing.assert_allclose(tr.attitude_deg[:, 1], yaw_pitch_roll[:, 1], atol=1e-6)
    np.testing.assert_allclose(tr.attitude_deg[:, 2], yaw_pitch_roll[:, 0], atol=1e-6)


def test_an_older_ulog_without_global_position_uses_its_gps_fixes() -> None:
    tr = load_track(ULG_OLD)
    gps = ULog(str(ULG_OLD)).get_dataset("vehicle_gps_position").data
    fixed = gps["fix_type"] >= 3
    np.testing.assert_allclose(tr.lat, gps["lat"][fixed] * 1e-7)
    np.testing.assert_allclose(tr.alt_m, gps["alt"][fixed] * 1e-3)
    assert tr.rel_alt_m[0] == 0.0


@pytest.mark.parametrize("suffix", [".bin", ".ulg", ".tlog", ".csv"])
def test_a_file_that_is_not_a_flight_log_is_a_value_error(tmp_path: Path, suffix: str) -> None:
    bad = tmp_path / f"x{suffix}"
    bad.write_bytes(b"not a flight log\n" * 20)
    with pytest.raises(ValueError, match=str(bad)):
        load_track(bad)
    with pytest.raises(ValueError, match="unsupported flight log"):
        load_track(tmp_path / "x.txt")


@given(st.binary(max_size=4000), st.sampled_from([".bin", ".ulg", ".tlog"]))
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_any_bytes_give_a_track_or_a_value_error(tmp_path: Path, data: bytes, suffix: str) -> None:
    f = tmp_path / f"fuzz{suffix}"
    # a real log's head with arbitrary bytes after it reaches deeper into the readers than noise alone
    head = (BIN if suffix == ".bin" else ULG_NEW if suffix == ".ulg" else DATA / "vtol_repeat.tlog").read_bytes()
    f.write_bytes(head[: len(data) % 3000] + data)
    try:
        tr = load_track(f)
    except ValueError:
        return
    assert tr.t_s.size >= 2 and np.all(np.diff(tr.t_s) > 0)

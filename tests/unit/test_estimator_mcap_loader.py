"""The offline estimator reads recordings: samples and calibrations in recorded order, bad payloads counted."""

from __future__ import annotations

from pathlib import Path

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Calibration, RssiSample
from rssiloc.schemas.validation import encode
from rssiloc.services.offline.loaders import load
from rssiloc.services.recorder.mcap_sink import McapSink


def test_mcap_samples_and_calibrations(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    samples = [RssiSample(10**18 + i, "v1", i % 2, 40.8, 29.36, 150.0, 100.0, -60.0 - i) for i in range(20)]
    cal = Calibration(10**18, "v1", 0, -50.0, 100.0, 2.2, 3.0, 40, "first-loiter")
    with McapSink(path) as sink:
        sink.write(keys.calibration("v1", 0), "application/json;Calibration", encode(cal), 1)
        for i, s in enumerate(samples):
            sink.write(keys.rssi("v1", s.channel), "application/json;RssiSample", encode(s), 2 + i)
        sink.write(keys.rssi("v1", 0), "application/json;RssiSample", b'{"t_ns": "soon"}', 100)
        sink.write(keys.position("v1"), "application/json;VehiclePosition", b"{}", 101)  # not an input: ignored
    loaded = load(path)
    assert loaded.samples == samples
    assert loaded.calibrations == [cal]
    assert dict(loaded.rejected) == {"bad_message": 1}

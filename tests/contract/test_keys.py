"""The key registry: every key is under the recorder's default, ids are single chunks, parse inverts the builders."""

from __future__ import annotations

import pytest
import zenoh

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Calibration, Estimate, RssiSample, ServiceStatus, SimTruth, VehiclePosition

CONCRETE = [
    (keys.rssi("v1", 0), "rssi", RssiSample, {"vehicle": "v1", "channel": "0"}),
    (keys.position("uav-7"), "position", VehiclePosition, {"vehicle": "uav-7"}),
    (keys.calibration("v1", 7), "calibration", Calibration, {"vehicle": "v1", "channel": "7"}),
    (keys.estimate("v1", 2, "gcs"), "estimate", Estimate, {"vehicle": "v1", "channel": "2", "site": "gcs"}),
    (keys.status("v1", "ingest"), "status", ServiceStatus, {"vehicle": "v1", "service": "ingest"}),
    (keys.truth("v1"), "truth", SimTruth, {"vehicle": "v1"}),
    (keys.alive("estimator", "host-12"), "alive", None, {"service": "estimator", "instance": "host-12"}),
]


@pytest.mark.parametrize(("key", "name", "cls", "ids"), CONCRETE, ids=[c[1] for c in CONCRETE])
def test_parse_inverts_builders(key: str, name: str, cls: type | None, ids: dict[str, str]) -> None:
    spec, parsed = keys.parse(key)
    assert (spec.name, spec.message, parsed) == (name, cls, ids)


def test_recorder_default_covers_every_registered_key() -> None:
    everything = zenoh.KeyExpr(keys.ALL)
    for spec in keys.REGISTRY:
        pattern = zenoh.KeyExpr(spec.template.replace("{vehicle}", "*").replace("{channel}", "*")
                                .replace("{site}", "*").replace("{service}", "*").replace("{instance}", "*"))
        assert everything.includes(pattern), spec.template
    for key, *_ in CONCRETE:
        assert everything.includes(zenoh.KeyExpr(key))


def test_wildcards_select_what_they_should() -> None:
    assert zenoh.KeyExpr(keys.rssi_all()).intersects(zenoh.KeyExpr(keys.rssi("v9", 5)))
    assert not zenoh.KeyExpr(keys.rssi_all()).intersects(zenoh.KeyExpr(keys.position("v9")))
    assert zenoh.KeyExpr(keys.estimate_all(site="gcs")).includes(zenoh.KeyExpr(keys.estimate("v1", 0, "gcs")))
    assert not zenoh.KeyExpr(keys.estimate_all(site="gcs")).intersects(zenoh.KeyExpr(keys.estimate("v1", 0, "onboard")))


@pytest.mark.parametrize("bad", ["", "a/b", "*", "**", "x" * 65, "sp ace", "alive"])
def test_bad_vehicle_ids_are_refused(bad: str) -> None:
    with pytest.raises(ValueError):
        keys.rssi(bad, 0)


@pytest.mark.parametrize("bad", [-1, 256, True, 1.0])
def test_bad_channels_are_refused(bad: object) -> None:
    with pytest.raises(ValueError):
        keys.rssi("v1", bad)  # type: ignore[arg-type]


def test_keys_outside_the_registry_are_refused() -> None:
    with pytest.raises(ValueError):
        keys.parse("rssiloc/v1/unknown/3")
    with pytest.raises(ValueError):
        keys.parse("other/v1/rssi/0")

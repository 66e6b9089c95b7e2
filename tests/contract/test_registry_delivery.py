"""One registry row per key with its delivery policy (issue 13, item 5): the rows say what the issue asks, the Bus
applies them, and no service chooses a cache depth or a history by hand."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import zenoh

from rssiloc.schemas import keys
from rssiloc.schemas.messages import (
    AutopilotState,
    Calibration,
    Estimate,
    GuidanceAck,
    GuidanceCommand,
    GuidancePlan,
    RssiSample,
    ServiceStatus,
    SimTruth,
    VehiclePosition,
)
from rssiloc.services.recorder import options as recorder
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.bus.zenoh_flags import build_config

SERVICES = Path(__file__).resolve().parents[2] / "services"

# name: message, delivery, cache, history, recovered, answers a plain get
EXPECTED = {
    "rssi": (RssiSample, keys.ADVANCED, 3600, True, True, False),
    "position": (VehiclePosition, keys.PLAIN, 0, False, False, True),
    "calibration": (Calibration, keys.ADVANCED, 1, True, True, True),
    "estimate": (Estimate, keys.ADVANCED, 1, True, False, True),
    "status": (ServiceStatus, keys.ADVANCED, 1, True, False, True),
    "truth": (SimTruth, keys.ADVANCED, 1, True, True, True),
    "autopilot": (AutopilotState, keys.PLAIN, 0, False, False, True),
    "plan": (GuidancePlan, keys.ADVANCED, 1, True, False, True),
    "command": (GuidanceCommand, keys.PLAIN, 0, False, False, True),  # never history: a stale go-to must not fly
    "ack": (GuidanceAck, keys.PLAIN, 0, False, False, True),
    "radio": (None, keys.PLAIN, 0, False, False, False),
    "radio-history": (None, keys.PLAIN, 0, False, False, False),
    "alive": (None, keys.LIVELINESS, 0, False, False, False),
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_each_row_has_its_delivery(name: str) -> None:
    spec = keys.BY_NAME[name]
    assert (spec.message, spec.delivery, spec.cache, spec.history, spec.recovered, spec.on_get) == EXPECTED[name]
    assert spec.publisher and spec.rate  # every row says who publishes and how often


def test_the_rows_are_consistent() -> None:
    assert [s.name for s in keys.REGISTRY] == list(keys.BY_NAME) and set(keys.BY_NAME) == set(EXPECTED)
    for spec in keys.REGISTRY:
        assert (spec.cache >= 1) == spec.advanced, spec.name  # a cache is an AdvancedPublisher's, and it has one
        assert not spec.recovered or (spec.advanced and spec.history), spec.name  # recovery needs the cache
        assert zenoh.KeyExpr(spec.pattern) == zenoh.KeyExpr(spec.template.format(
            vehicle="*", channel="*", site="*", service="*", instance="*")), spec.name


def test_the_recorders_recovered_keys_come_from_the_registry() -> None:
    assert recorder.RECOVERED_KEYS == keys.RECOVERED
    # the same three expressions the recorder recovered before the registry carried the policy
    assert (keys.rssi_all(), keys.calibration_all(), f"{keys.ROOT}/*/truth") == keys.RECOVERED


@pytest.mark.parametrize(("expr", "row"), [
    (keys.rssi("v1", 3), "rssi"),
    (keys.rssi_all(), "rssi"),
    (keys.rssi_all("v1"), "rssi"),
    ("rssiloc/*/rssi/1$*", "rssi"),
    (keys.calibration_all("v7"), "calibration"),
    (keys.estimate_all(site="gcs"), "estimate"),
    (keys.estimate_all(), "estimate"),
    (keys.status("all", "recorder"), "status"),
    ("rssiloc/*/status/*", "status"),
    ("rssiloc/*/truth", "truth"),
    ("rssiloc/*/position", "position"),
    ("rssiloc/alive/*/*", "alive"),
    (keys.ALL, None),  # spans every row: a plain subscriber
    ("rssiloc/*/rssi/**", None),  # `**` may reach keys outside the row
    ("rssiloc/*/*/0", None),
    ("rssiloc/v1/unknown/3", None),
    ("other/**", None),
])
def test_a_key_expression_takes_the_row_that_includes_it(expr: str, row: str | None) -> None:
    spec = keys.spec_for(expr)
    assert (spec.name if spec else None) == row
    including = [s.name for s in keys.REGISTRY if zenoh.KeyExpr(s.pattern).includes(zenoh.KeyExpr(expr))]
    if row is not None:  # the pure-string rule agrees with zenoh's own inclusion
        assert including == [row]
    else:
        assert len(including) != 1 or "**" in expr


def test_no_service_chooses_a_cache_or_a_history_by_hand() -> None:
    """Every bus.publish / publish_raw / declare_publisher call in services/ leaves the depth to the registry, and
    every subscribe leaves history to it, except the recorder's explicit --recover / live-only choice."""
    offenders = []
    for path in SERVICES.rglob("*.py"):
        if "_generated" in path.parts or path.name == "bus.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Attribute):
                continue
            name, kws = node.func.attr, {k.arg for k in node.keywords}
            if name in ("publish", "publish_raw", "declare_publisher") and "cache" in kws:
                offenders.append(f"{path.name}:{node.lineno} {name}(cache=...)")
            if (name == "publish" and len(node.args) > 2) or (name == "publish_raw" and len(node.args) > 3):
                offenders.append(f"{path.name}:{node.lineno} {name} with a positional cache")
            if name in ("subscribe", "subscribe_raw") and "history" in kws and path.parent.name != "recorder":
                offenders.append(f"{path.name}:{node.lineno} {name}(history=...)")
    assert offenders == []


def test_the_bus_declares_what_the_row_says() -> None:
    bus = Bus(zenoh.open(build_config(listen=["tcp/127.0.0.1:0"])))  # a loopback peer, scouting off
    try:
        kinds = {
            keys.rssi("v1", 0): "AdvancedPublisher",
            keys.position("v1"): "Publisher",
            keys.calibration("v1", 0): "AdvancedPublisher",
            keys.estimate("v1", 0, "gcs"): "AdvancedPublisher",
            keys.status("v1", "estimator"): "AdvancedPublisher",  # every service's status alike
            keys.status("all", "recorder"): "AdvancedPublisher",
            keys.truth("v1"): "AdvancedPublisher",
            "elsewhere/x": "Publisher",  # outside the registry: plain
        }
        for key, kind in kinds.items():
            assert type(bus.declare_publisher(key, "RssiSample")).__name__ == kind, key
        assert [bus.cache_depth(k) for k in kinds] == [3600, 0, 1, 1, 1, 1, 1, 0]
        bus.set_cache("rssi", 20)
        assert bus.cache_depth(keys.rssi("v2", 5)) == 20 and keys.BY_NAME["rssi"].cache == 3600
        for row, depth in (("position", 5), ("rssi", 0)):
            with pytest.raises(ValueError):
                bus.set_cache(row, depth)
        assert type(bus.declare_publisher(keys.rssi("v3", 0), "RssiSample", cache=0)).__name__ == "Publisher"
    finally:
        bus.close()


def test_the_readme_table_has_one_line_per_row() -> None:
    lines = keys.markdown_table().splitlines()
    assert len(lines) == 2 + len(keys.REGISTRY)
    for spec, line in zip(keys.REGISTRY, lines[2:], strict=True):
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[0] == f"`{spec.template}`" and cells[4] == (str(spec.cache) if spec.cache else "-")
        assert cells[5] == ("yes" if spec.recovered else "no") and cells[6] == ("yes" if spec.on_get else "no")

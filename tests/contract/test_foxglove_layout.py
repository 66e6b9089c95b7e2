"""deploy/foxglove-layout.json: built by services/view/layout.py (foxglove-sdk's layout types), up to date, and every
topic and plot path it names is one rssiloc serves, with a datatype Foxglove's parser gives it (a path into a field
Studio has no datatype for plots nothing)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from rssiloc.schemas.messages import RssiSample
from rssiloc.schemas.validation import jsonschema_of
from rssiloc.services.runtime.foxglove import topics
from rssiloc.services.runtime.foxglove.plot import REGION_STATS_SCHEMA
from rssiloc.services.view.layout import build_layout, quoted, render
from tests.contract.test_foxglove_schemas import parse_json_schema

LAYOUT = Path(__file__).resolve().parents[2] / "deploy" / "foxglove-layout.json"


def _panels(node: Any) -> list[dict[str, Any]]:
    if node.get("type") == "panel":
        return [node]
    return [p for item in node.get("items", []) for p in _panels(item["content"])]


def test_the_layout_file_is_up_to_date() -> None:
    assert LAYOUT.read_text() == render(build_layout()), "run python -m rssiloc.services.view.layout > " + str(LAYOUT)


def test_map_plots_and_messages_name_what_rssiloc_serves() -> None:
    panels = {p["panelType"]: p for p in _panels(json.loads(LAYOUT.read_text())["content"])}
    assert set(panels) == {"Map", "Plot", "RawMessages"}
    map_topics = set(panels["Map"]["config"]["topicConfig"])
    assert all(topics.is_map_topic(t) for t in map_topics)
    assert {topics.track("v1"), topics.position("v1"), topics.region95("v1", 0, "gcs", "ml"), topics.plan("v1"),
            topics.FENCE, topics.loiter("v1")} <= map_topics
    plots = [p for p in _panels(json.loads(LAYOUT.read_text())["content"]) if p["panelType"] == "Plot"]
    paths = [s["value"] for p in plots for s in p["config"]["paths"]]
    rssi_fields = {f["name"] for f in parse_json_schema(jsonschema_of(RssiSample), "RssiSample")["RssiSample"]}
    stats_fields = {f["name"] for f in parse_json_schema(REGION_STATS_SCHEMA, "s")["s"]}
    for path in paths:
        topic, field = path.rsplit(".", 1)
        if topic.startswith('"'):  # an rssiloc key: quoted, as Foxglove's message path syntax asks
            assert "/rssi/" in topic and field in rssi_fields and quoted(json.loads(topic)) == topic
        else:
            assert topic.endswith("/stats") and field in stats_fields, path
    assert any(p.endswith(".radius95_m") for p in paths) and any(p.endswith(".rssi_dbm") for p in paths)

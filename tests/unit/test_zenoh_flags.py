"""The zenoh flags every service takes build the config they promise."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from rssiloc.services.runtime.bus.zenoh_flags import add_zenoh_args, build_config, config_from_args


def conf_json(conf: object, key: str) -> object:
    return json.loads(conf.get_json(key))  # type: ignore[attr-defined]


def test_flags_map_onto_the_config() -> None:
    parser = argparse.ArgumentParser()
    add_zenoh_args(parser)
    args = parser.parse_args(["--mode", "client", "--connect", "tcp/127.0.0.1:7447", "--connect", "tcp/10.0.0.1:7447",
                              "--listen", "tcp/127.0.0.1:0", "--no-multicast-scouting"])
    conf = config_from_args(args)
    assert conf_json(conf, "mode") == "client"
    assert conf_json(conf, "connect/endpoints") == ["tcp/127.0.0.1:7447", "tcp/10.0.0.1:7447"]
    assert conf_json(conf, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert conf_json(conf, "scouting/multicast/enabled") is False
    assert conf_json(conf, "scouting/gossip/enabled") is False
    # a client waits for its router instead of giving up
    assert conf_json(conf, "connect/timeout_ms") == {"client": -1}


def test_config_file_is_read_and_flags_override_it(tmp_path: Path) -> None:
    path = tmp_path / "z.json5"
    path.write_text('{ mode: "router", listen: { endpoints: ["tcp/127.0.0.1:17001"] } }')
    conf = build_config(mode="peer", config_file=path)
    assert conf_json(conf, "mode") == "peer"  # a flag given explicitly wins
    assert conf_json(conf, "listen/endpoints") == ["tcp/127.0.0.1:17001"]
    # without --mode, the file's mode wins over the service's default (peer)
    assert conf_json(build_config(config_file=path), "mode") == "router"


def test_missing_or_bad_config_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not found"):
        build_config(config_file=tmp_path / "nope.json5")
    bad = tmp_path / "bad.json5"
    bad.write_text("{ this is not json5")
    with pytest.raises(ValueError, match="bad zenoh config"):
        build_config(config_file=bad)

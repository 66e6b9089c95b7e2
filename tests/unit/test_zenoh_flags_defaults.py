"""Safe network defaults: without flags nothing listens beyond loopback and nothing scouts;
with --config the file's mode/listen/scouting win unless a flag is given explicitly."""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

import pytest

from rssiloc.services.runtime.bus import router
from rssiloc.services.runtime.bus.zenoh_flags import add_zenoh_args, build_config, config_from_args
from tests.support.zenoh_configs import SERVICES, get


def listen_for(conf: object, mode: str) -> list[str]:
    value = get(conf, "listen/endpoints")
    return list(value.get(mode) or []) if isinstance(value, dict) else list(value)


def parse(argv: list[str], module: str = "rssiloc.services.ingest.__main__") -> argparse.Namespace:
    return importlib.import_module(module).build_parser().parse_args(argv)


def is_loopback(endpoint: str) -> bool:
    return endpoint.split("/", 1)[1].rsplit(":", 1)[0] in ("127.0.0.1", "[::1]", "localhost")


@pytest.mark.parametrize("module", sorted(SERVICES))
def test_every_service_without_flags_is_loopback_only_and_does_not_scout(module: str) -> None:
    conf = config_from_args(parse(SERVICES[module], module))
    mode = get(conf, "mode")
    assert mode == ("router" if module == "rssiloc.services.runtime.bus.router" else "peer")
    assert get(conf, "scouting/multicast/enabled") is False
    assert get(conf, "scouting/gossip/enabled") is False
    endpoints = listen_for(conf, mode)
    assert endpoints and all(is_loopback(e) for e in endpoints), endpoints
    # no mode is left with zenoh's built-in tcp/[::] listener
    for m in ("router", "peer"):
        assert all(is_loopback(e) for e in listen_for(conf, m)), (m, get(conf, "listen/endpoints"))


def test_router_default_endpoint_is_loopback_7447() -> None:
    conf = config_from_args(router.build_parser().parse_args([]))
    assert get(conf, "mode") == "router"
    assert listen_for(conf, "router") == ["tcp/127.0.0.1:7447"]


def test_peer_default_listener_is_loopback_on_a_free_port() -> None:
    assert listen_for(build_config(), "peer") == ["tcp/127.0.0.1:0"]


def test_exposing_a_port_or_scouting_is_an_explicit_flag() -> None:
    conf = config_from_args(parse(["--listen", "tcp/10.0.0.2:7447", "--multicast-scouting"]))
    assert get(conf, "listen/endpoints") == ["tcp/10.0.0.2:7447"]
    assert get(conf, "scouting/multicast/enabled") is True
    assert get(conf, "scouting/gossip/enabled") is True
    conf = config_from_args(parse(["--no-multicast-scouting"]))  # still accepted: the command-line contract
    assert get(conf, "scouting/multicast/enabled") is False


def test_scouting_flags_are_exclusive(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser()
    add_zenoh_args(parser)
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(["--multicast-scouting", "--no-multicast-scouting"])
    assert exc.value.code == 2
    assert "not allowed with" in capsys.readouterr().err


def test_config_file_mode_wins_without_mode_flag(tmp_path: Path) -> None:
    path = tmp_path / "peer.json5"
    path.write_text('{ mode: "peer", connect: { endpoints: ["tcp/127.0.0.1:17000"] } }')
    # rssiloc router's default is router, yet the file says peer and no --mode was given
    assert get(config_from_args(router.build_parser().parse_args(["--config", str(path)])), "mode") == "peer"
    assert get(config_from_args(parse(["--config", str(path), "--mode", "client"])), "mode") == "client"


def test_config_file_listen_and_scouting_win_without_flags(tmp_path: Path) -> None:
    path = tmp_path / "z.json5"
    path.write_text('{ mode: "router", listen: { endpoints: ["tcp/10.77.0.2:7447"] }, '
                    'scouting: { multicast: { enabled: true } } }')
    conf = config_from_args(parse(["--config", str(path)]))
    assert get(conf, "mode") == "router"
    assert get(conf, "listen/endpoints") == ["tcp/10.77.0.2:7447"]
    assert get(conf, "scouting/multicast/enabled") is True  # the file's
    assert get(conf, "scouting/gossip/enabled") is False  # the file is silent: the safe default
    flags = config_from_args(parse(["--config", str(path), "--listen", "tcp/127.0.0.1:7500",
                                    "--no-multicast-scouting"]))
    assert get(flags, "listen/endpoints") == ["tcp/127.0.0.1:7500"]
    assert get(flags, "scouting/multicast/enabled") is False


def test_config_file_silent_on_listen_gets_loopback(tmp_path: Path) -> None:
    silent = tmp_path / "silent.json5"
    silent.write_text('{ mode: "router" }')
    assert listen_for(build_config(config_file=silent), "router") == ["tcp/127.0.0.1:7447"]
    # a per-mode file that names only another mode: that entry is kept, this mode gets loopback
    other = tmp_path / "other.json5"
    other.write_text('{ listen: { endpoints: { router: ["tcp/10.77.0.2:7447"] } } }')
    conf = build_config(config_file=other)
    assert get(conf, "mode") == "peer"
    assert listen_for(conf, "peer") == ["tcp/127.0.0.1:0"]
    assert listen_for(conf, "router") == ["tcp/10.77.0.2:7447"]


def test_config_file_may_choose_to_listen_nowhere(tmp_path: Path) -> None:
    path = tmp_path / "none.json5"
    path.write_text('{ listen: { endpoints: [] } }')
    assert get(build_config(config_file=path), "listen/endpoints") == []


def test_a_client_that_can_reach_nothing_is_an_argument_error(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ValueError, match="--mode client needs --connect"):
        build_config(mode="client")
    # before any session: the service exits 2 with one line
    assert router.main(["--mode", "client"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rssiloc router: error: --mode client needs --connect"), err
    path = tmp_path / "client.json5"
    path.write_text('{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:17000"] } }')
    assert get(build_config(config_file=path), "connect/endpoints") == ["tcp/127.0.0.1:17000"]
    assert get(build_config(mode="client", multicast_scouting=True), "mode") == "client"

"""`--cfg KEY:VALUE` (issue 13, item 4): any zenoh setting, as zenoh's examples take it, applied over the --config
file and under the explicit flags; a bad KEY or VALUE is one line and exit 2 before any session opens."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

from rssiloc.services.runtime.bus import router
from rssiloc.services.runtime.bus.zenoh_flags import build_config, config_from_args
from tests.support.zenoh_configs import SERVICES, get


@pytest.mark.timeout(30)
@pytest.mark.parametrize("module", sorted(SERVICES))
def test_every_service_takes_cfg(module: str) -> None:
    mod = importlib.import_module(module)
    args = mod.build_parser().parse_args([*SERVICES[module], "--cfg", "transport/unicast/max_links:2",
                                          "--cfg", 'connect/endpoints:["tcp/127.0.0.1:17447"]'])
    conf = config_from_args(args)
    assert get(conf, "transport/unicast/max_links") == 2
    assert get(conf, "connect/endpoints") == ["tcp/127.0.0.1:17447"]  # a VALUE may hold ':' itself


@pytest.mark.timeout(30)
def test_without_cfg_nothing_changes() -> None:
    assert get(config_from_args(router.build_parser().parse_args([])), "transport/unicast/max_links") == \
        get(build_config(), "transport/unicast/max_links")


@pytest.mark.timeout(30)
def test_cfg_wins_over_the_file_and_the_flags_win_over_cfg(tmp_path: Path) -> None:
    path = tmp_path / "z.json5"
    path.write_text('{ mode: "router", transport: { unicast: { max_links: 3 } }, '
                    'scouting: { multicast: { enabled: true } } }')
    conf = build_config(config_file=path, cfg=[("transport/unicast/max_links", "4"), ("mode", '"peer"')])
    assert get(conf, "transport/unicast/max_links") == 4
    assert get(conf, "mode") == "peer"
    assert get(conf, "scouting/multicast/enabled") is True  # the file's, untouched by --cfg
    flags = build_config(mode="client", connect=["tcp/127.0.0.1:17000"], multicast_scouting=False, config_file=path,
                         cfg=[("mode", '"peer"'), ("scouting/multicast/enabled", "true")])
    assert get(flags, "mode") == "client"
    assert get(flags, "scouting/multicast/enabled") is False


@pytest.mark.timeout(30)
def test_cfg_counts_as_said_so_the_safe_defaults_step_aside() -> None:
    conf = build_config(cfg=[("scouting/gossip/enabled", "true"), ("listen/endpoints", '["tcp/127.0.0.1:17500"]')])
    assert get(conf, "scouting/gossip/enabled") is True
    assert get(conf, "scouting/multicast/enabled") is False  # not said: the safe default
    assert get(conf, "listen/endpoints") == ["tcp/127.0.0.1:17500"]
    # a client whose only endpoint comes from --cfg can reach its router: no argument error
    client = build_config(mode="client", cfg=[("connect/endpoints", '["tcp/127.0.0.1:17000"]')])
    assert get(client, "connect/endpoints") == ["tcp/127.0.0.1:17000"]


@pytest.mark.timeout(30)
@pytest.mark.parametrize(("item", "why"), [
    ("nope/such/key:1", "unknown key"),
    ("transport/unicast/max_links:many", "expected array, boolean, null, number, object, or string"),
    ('transport/unicast/max_links:"2"', "error parsing number"),
    ('mode:"bogus"', "unknown variant `bogus`"),
])
def test_a_bad_key_or_value_is_one_line_and_exit_2(item: str, why: str, capsys: pytest.CaptureFixture[str]) -> None:
    key, value = item.split(":", 1)
    with pytest.raises(ValueError, match="--cfg"):
        build_config(cfg=[(key, value)])
    assert router.main(["--cfg", item]) == 2  # service_main: before any session
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"rssiloc router: error: --cfg {item}: "), err
    assert why in err[0] and " at /" not in err[0], err


@pytest.mark.timeout(30)
@pytest.mark.parametrize("item", ["no-colon", ":1", "mode:", "  :  "])
def test_a_malformed_pair_is_an_argparse_error(item: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        router.main(["--cfg", item])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "expected KEY:VALUE" in err[0], err

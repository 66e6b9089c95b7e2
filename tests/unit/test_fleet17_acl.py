"""`rssiloc fleet-config` (issue 17): the GCS router's access control for N vehicles from the one-vehicle template,
each vehicle's CN held to its own keys, accepted by zenoh for 1, 3 and 50 vehicles."""

from __future__ import annotations

import json
import string
from pathlib import Path

import pytest
import zenoh

from rssiloc.services.runtime.fleet import acl as fleet_acl
from rssiloc.services.runtime.fleet.config import main, render

pytestmark = pytest.mark.timeout(60)

TEMPLATE = Path(__file__).resolve().parents[2] / "deploy" / "tls" / "gcs-router.json5.template"
VALUES = {"GCS_ADDRESS": "10.77.0.2", "CA": "/etc/rssiloc/ca.pem", "KEY": "/etc/rssiloc/gcs.key",
          "CERT": "/etc/rssiloc/gcs.pem"}


def fleet(n: int) -> list[str]:
    return [f"v{i}" for i in range(1, n + 1)]


def acl_of(text: str) -> dict:
    return json.loads(str(zenoh.Config.from_json5(text)))["access_control"]


@pytest.mark.parametrize("n", [1, 3, 50])
def test_rendered_fleet_config_is_accepted_by_zenoh_and_holds_each_cn_to_its_own_keys(n: int) -> None:
    vehicles = fleet(n)
    text = render(TEMPLATE.read_text(), vehicles, VALUES)
    acl = acl_of(text)  # zenoh parses it (and its access_control) as a router config
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert '"default_permission": "deny"' in text  # written out, not left to zenoh's default
    rules = {r["id"]: r for r in acl["rules"]}
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert len(rules) == len(acl["rules"]) and len(subjects) == len(acl["subjects"])  # ids unique
    for v in vehicles:
        mine = [p for p in acl["policies"] if f"vehicle-{v}" in p["subjects"]]
        assert len(mine) == 1 and mine[0]["subjects"] == [f"vehicle-{v}"]
        assert subjects[f"vehicle-{v}"]["cert_common_names"] == [v]  # its own CN only
        own_data = [k for r in mine[0]["rules"] for k in rules[r]["key_exprs"] if k.startswith("rssiloc/")
                    and not k.startswith("rssiloc/alive/")]
        assert own_data and all(k.startswith(f"rssiloc/{v}/") for k in own_data), own_data
        # every put/reply it may send or receive is under its own prefix (or services' liveliness): never another's
        for r in mine[0]["rules"]:
            if set(rules[r]["messages"]) & {"put", "delete", "reply"}:
                assert all(k.startswith((f"rssiloc/{v}/", "rssiloc/alive/")) for k in rules[r]["key_exprs"]), r
    # the local services' policy and the wildcard control rules are there once, not per vehicle
    assert sum("local-tcp" in p["subjects"] for p in acl["policies"]) == 1
    assert len(acl["policies"]) == n + 1
    assert fleet_acl.MARKER not in text


def test_one_vehicle_renders_the_templates_own_rules() -> None:
    by_hand = string.Template(TEMPLATE.read_text()).substitute({**VALUES, "VEHICLE": "v7"})
    want, got = acl_of(by_hand), acl_of(render(TEMPLATE.read_text(), ["v7"], VALUES))

    def strip(acl: dict) -> list:  # the same rules, ids aside (the fleet's per-vehicle ids end in -v7)
        return sorted(json.dumps({k: v for k, v in r.items() if k != "id"}, sort_keys=True) for r in acl["rules"])

    assert strip(got) == strip(want)
    assert [s["cert_common_names"] for s in got["subjects"]] == [s["cert_common_names"] for s in want["subjects"]]
    # the rest of the router's settings come through unchanged
    for key in ("listen", "transport", "scouting", "mode"):
        assert json.loads(str(zenoh.Config.from_json5(by_hand)))[key] == \
            json.loads(str(zenoh.Config.from_json5(render(TEMPLATE.read_text(), ["v7"], VALUES))))[key]


@pytest.mark.parametrize("vehicles", [[""], ["v1", "v1"], ["v/1"], ["a*"], []])
def test_bad_vehicle_lists_are_refused(vehicles: list[str]) -> None:
    with pytest.raises(ValueError):
        fleet_acl.check_vehicles(vehicles)


def test_command_writes_once_and_refuses_to_overwrite(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "gcs-router.json5"
    sets = [a for k, v in VALUES.items() for a in ("--set", f"{k}={v}")]
    assert main(["--template", str(TEMPLATE), "--vehicles", "v1,v2,v3", *sets, "--out", str(out)]) == 0
    first = out.read_text()
    assert first.startswith("// rendered by `rssiloc fleet-config`")
    assert len(acl_of(first)["policies"]) == 4
    assert main(["--template", str(TEMPLATE), "--vehicles", "v9", *sets, "--out", str(out)]) == 2
    assert out.read_text() == first  # an existing file is never overwritten
    assert "exists" in capsys.readouterr().err
    # a missing placeholder value, a bad id, a missing template: exit 2, one line, nothing written
    for argv in (["--vehicles", "v1", "--set", "CA=/x"], ["--vehicles", "v1,v 2", *sets],
                 ["--vehicles", "v1", "--set", "VEHICLE=v2", *sets]):
        target = tmp_path / "no.json5"
        assert main(["--template", str(TEMPLATE), *argv, "--out", str(target)]) == 2
        assert not target.exists()
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "error:" in err, err
    assert main(["--template", str(tmp_path / "none"), "--vehicles", "v1", "--out", "-"]) == 2

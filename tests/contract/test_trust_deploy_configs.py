"""The deploy/ router files bind what they say (issue 12, item 8): never every interface, scouting off, and the TLS
ground router's access control lets a vehicle receive only its own keys. (tests/e2e/test_netns_tls.py proves the
access control on a real link; this pins the files themselves, as zenoh reads them.)"""

from __future__ import annotations

import json
import string
from pathlib import Path
from typing import Any

import pytest
import zenoh

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
WILDCARD_HOSTS = ("0.0.0.0", "[::]", "")
VEHICLE = "v1"
PLACEHOLDERS = {"GCS_ADDRESS": "10.77.0.2", "CA": "/etc/rssiloc/tls/ca.pem", "KEY": "/etc/rssiloc/tls/h.key",
                "CERT": "/etc/rssiloc/tls/h.pem", "VEHICLE": VEHICLE}


def load(path: Path, tmp_path: Path) -> tuple[zenoh.Config, str]:
    text = path.read_text()
    if path.suffix == ".template":
        text = string.Template(text).substitute(PLACEHOLDERS)
        path = tmp_path / path.stem
        path.write_text(text)
    return zenoh.Config.from_file(str(path)), text


def get(conf: zenoh.Config, key: str) -> Any:
    return json.loads(conf.get_json(key))


def host(endpoint: str) -> str:
    return endpoint.split("/", 1)[1].split("#", 1)[0].rsplit(":", 1)[0]


FILES = sorted(p.relative_to(DEPLOY) for p in [*DEPLOY.glob("*.json5"), *DEPLOY.glob("tls/*.template")])


def test_the_four_router_files_are_all_checked() -> None:
    assert [str(p) for p in FILES] == ["gcs-router.json5", "tls/gcs-router.json5.template",
                                       "tls/uav-router.json5.template", "uav-router.json5"]


@pytest.mark.parametrize("name", [str(p) for p in FILES])
def test_router_file_binds_named_interfaces_only_and_does_not_scout(name: str, tmp_path: Path) -> None:
    conf, text = load(DEPLOY / name, tmp_path)
    endpoints = get(conf, "listen/endpoints")
    assert isinstance(endpoints, list) and endpoints, endpoints  # explicit, not zenoh's per-mode [::] default
    assert not [e for e in endpoints if host(e) in WILDCARD_HOSTS], endpoints
    assert "tcp/127.0.0.1:7447" in endpoints  # the host's own services, as clients on loopback
    assert get(conf, "scouting/multicast/enabled") is False
    assert get(conf, "scouting/gossip/enabled") is False
    assert "// Binds:" in text, "each file says which interface it binds and why"


def test_gcs_plain_router_listens_where_the_aircraft_dials(tmp_path: Path) -> None:
    gcs, _ = load(DEPLOY / "gcs-router.json5", tmp_path)
    uav, _ = load(DEPLOY / "uav-router.json5", tmp_path)
    dialled = get(uav, "connect/endpoints")
    assert dialled and set(dialled) <= set(get(gcs, "listen/endpoints")), (dialled, get(gcs, "listen/endpoints"))
    assert get(uav, "listen/endpoints") == ["tcp/127.0.0.1:7447"]  # the aircraft opens no port


def test_tls_ground_router_lets_a_vehicle_receive_only_its_own_keys(tmp_path: Path) -> None:
    conf, _ = load(DEPLOY / "tls" / "gcs-router.json5.template", tmp_path)
    acl = get(conf, "access_control")
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    vehicle_subjects = {s["id"] for s in acl["subjects"] if s.get("cert_common_names") == [VEHICLE]}
    vehicle_rules = [rules[r] for p in acl["policies"] if set(p["subjects"]) & vehicle_subjects for r in p["rules"]]
    assert vehicle_rules
    own = (f"rssiloc/{VEHICLE}/", "rssiloc/alive/")
    # what carries data: in, what it publishes (and its caches' replies); out, what it receives, and the queryables
    # and liveliness that would tell it another vehicle's keys exist
    carriers = {"ingress": {"put", "delete", "reply"},
                "egress": {"put", "delete", "reply", "liveliness_token", "declare_queryable"}}
    for flow, messages in carriers.items():
        carrying = [r for r in vehicle_rules if flow in r["flows"] and messages & set(r["messages"])]
        assert carrying, flow
        for rule in carrying:
            assert rule["permission"] == "allow"
            assert all(k.startswith(own) for k in rule["key_exprs"]), (flow, rule)
    # the vehicle's own commands from the GCS are among what it receives
    egress_put = [r for r in vehicle_rules if "egress" in r["flows"] and "put" in r["messages"]]
    assert any(f"rssiloc/{VEHICLE}/**" in r["key_exprs"] for r in egress_put)

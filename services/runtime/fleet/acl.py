"""A ground router's access control for N vehicles, from the rules written once for one vehicle `${VEHICLE}`.

Entry: `expand(acl, vehicles)` (one vehicle's rules -> every vehicle's) and `minimal(full, defaults)`.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

from rssiloc.schemas import keys

# what `${VEHICLE}` becomes before the template is parsed: a valid key chunk and CN that no real vehicle id is
# (keys' ids are letters, digits, '-' and '_', but never this), so it can be found again in the parsed rules
MARKER = "fleet-vehicle-placeholder"


def check_vehicles(vehicles: Sequence[str]) -> list[str]:
    """The vehicle ids, each a valid key chunk, each once, at least one; ValueError otherwise."""
    out = [v.strip() for v in vehicles]
    if not out or any(not v for v in out):
        raise ValueError(f"vehicles {','.join(vehicles)!r}: expected ids such as v1,v2")
    for v in out:
        keys.rssi(v, 0)  # ValueError for an id that is not a key chunk
        if MARKER in v:
            raise ValueError(f"vehicle {v!r}: reserved")
    dupes = sorted({v for v in out if out.count(v) > 1})
    if dupes:
        raise ValueError(f"vehicles: {', '.join(dupes)} given twice")
    return out


def _names_vehicle(item: Any) -> bool:
    return MARKER in json.dumps(item)


def _for_vehicle(item: dict[str, Any], vehicle: str) -> dict[str, Any]:
    copy: dict[str, Any] = json.loads(json.dumps(item).replace(MARKER, vehicle))
    if isinstance(copy.get("id"), str):
        copy["id"] = f"{copy['id']}-{vehicle}"
    return copy


def expand(acl: dict[str, Any], vehicles: Sequence[str]) -> dict[str, Any]:
    """`acl` (a zenoh access_control object whose per-vehicle parts name MARKER) for every vehicle in `vehicles`."""
    fleet = check_vehicles(vehicles)
    out = dict(acl)
    per_vehicle_ids: set[str] = set()
    for section in ("rules", "subjects"):
        items: list[dict[str, Any]] = list(acl.get(section) or [])
        expanded: list[dict[str, Any]] = []
        for item in items:
            if _names_vehicle(item):
                per_vehicle_ids.add(str(item.get("id")))
                expanded += [_for_vehicle(item, v) for v in fleet]
            else:
                expanded.append(item)
        out[section] = expanded
    policies: list[dict[str, Any]] = []
    for policy in acl.get("policies") or []:
        refs = [*policy.get("rules", []), *policy.get("subjects", [])]
        if not any(r in per_vehicle_ids for r in refs) and not _names_vehicle(policy):
            policies.append(policy)
            continue
        for v in fleet:
            copy = json.loads(json.dumps(policy).replace(MARKER, v))
            for field in ("rules", "subjects"):
                copy[field] = [f"{r}-{v}" if r in per_vehicle_ids else r for r in policy.get(field, [])]
            if isinstance(copy.get("id"), str):
                copy["id"] = f"{copy['id']}-{v}"
            policies.append(copy)
    out["policies"] = policies
    return out


def minimal(full: dict[str, Any], defaults: dict[str, Any]) -> dict[str, Any]:
    """The settings of `full` that differ from `defaults` (recursively through objects); lists and values whole."""
    out: dict[str, Any] = {}
    for key, value in full.items():
        base = defaults.get(key, object())
        if isinstance(value, dict) and isinstance(base, dict):
            diff = minimal(value, base)
            if diff:
                out[key] = diff
        elif value != base:
            out[key] = value
    return out

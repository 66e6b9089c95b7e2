"""What `rssiloc status` prints, from what it heard: the liveliness tokens (service, instance) and the newest
ServiceStatus of each (vehicle, service, instance). Pure: no Zenoh."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

from rssiloc.schemas.messages import ServiceStatus

SHOWN_COUNTERS = 4  # the largest counters shown in the table (all of them in --json)


@dataclass(frozen=True)
class Row:
    """One service instance: alive (its liveliness token is up), and its newest status per vehicle, if any."""

    service: str
    instance: str
    alive: bool
    statuses: tuple[ServiceStatus, ...] = field(default_factory=tuple)


def rows(alive: Iterable[tuple[str, str]], statuses: Iterable[ServiceStatus], vehicle: str | None = None
         ) -> list[Row]:
    """One Row per (service, instance) alive or reporting (a status without a token: the service stopped or is
    unreachable, alive False), sorted by service then instance; only `vehicle`'s statuses when given (a service
    alive with none for it is still listed). The newest status per (vehicle, service, instance) by t_ns."""
    newest: dict[tuple[str, str, str], ServiceStatus] = {}
    for s in statuses:
        if vehicle is not None and s.vehicle != vehicle:
            continue
        k = (s.service, s.instance, s.vehicle)
        if k not in newest or s.t_ns >= newest[k].t_ns:
            newest[k] = s
    up = set(alive)
    names = up | {(svc, inst) for svc, inst, _v in newest}
    return [Row(svc, inst, (svc, inst) in up,
                tuple(sorted((s for (sv, i, _v), s in newest.items() if (sv, i) == (svc, inst)),
                             key=lambda s: s.vehicle)))
            for svc, inst in sorted(names)]


def _when(t_ns: int) -> str:
    return "-" if t_ns <= 0 else datetime.fromtimestamp(t_ns / 1e9, UTC).strftime("%Y-%m-%d %H:%M:%S")


def format_table(table: list[Row]) -> str:
    """A text table: service, instance, alive, vehicle, newest source time (UTC), version, the largest counters."""
    lines = [f"{'service':<10} {'instance':<16} {'alive':<5} {'vehicle':<8} {'source time (UTC)':<19} "
             f"{'version':<8} counters"]
    for r in table:
        for s in r.statuses or (None,):
            if s is None:
                lines.append(f"{r.service:<10} {r.instance:<16} {'yes' if r.alive else 'no':<5} {'-':<8} {'-':<19} "
                             f"{'-':<8} (no status heard)")
                continue
            top = sorted(s.counters.items(), key=lambda kv: (-kv[1], kv[0]))[:SHOWN_COUNTERS]
            counters = ", ".join(f"{k} {v}" for k, v in top) or "-"
            lines.append(f"{r.service:<10} {r.instance:<16} {'yes' if r.alive else 'no':<5} {s.vehicle:<8} "
                         f"{_when(s.t_ns):<19} {s.version or '-':<8} {counters}")
    return "\n".join(lines)


def as_json(table: list[Row]) -> dict[str, Any]:
    """{"services": [{service, instance, alive, statuses: [{vehicle, t_ns, version, counters}]}]}."""
    return {"services": [{"service": r.service, "instance": r.instance, "alive": r.alive,
                          "statuses": [{"vehicle": s.vehicle, "t_ns": s.t_ns, "version": s.version,
                                        "counters": dict(s.counters)} for s in r.statuses]} for r in table]}

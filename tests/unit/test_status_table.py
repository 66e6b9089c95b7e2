"""`rssiloc status`'s table (services/status/table.py): one row per service instance, alive or only reporting, the
newest status per vehicle by source time, the vehicle filter, and the JSON shape."""

from __future__ import annotations

from rssiloc.schemas.messages import ServiceStatus
from rssiloc.services.status.table import as_json, format_table, rows


def st(service: str, instance: str, t_ns: int, vehicle: str = "v1", **counters: int) -> ServiceStatus:
    return ServiceStatus(t_ns, vehicle, service, instance, counters, "0.1")


def test_rows_take_the_newest_status_and_mark_what_has_no_token() -> None:
    heard = [st("ingest", "a", 5, received=10), st("ingest", "a", 9, received=20), st("ingest", "a", 7, received=15),
             st("recorder", "old", 3, recorded=1)]
    table = rows({("ingest", "a"), ("estimator", "e")}, heard)
    assert [(r.service, r.instance, r.alive) for r in table] == [("estimator", "e", True), ("ingest", "a", True),
                                                                  ("recorder", "old", False)]
    assert [s.counters["received"] for s in table[1].statuses] == [20]
    assert table[0].statuses == ()
    text = format_table(table)
    assert "(no status heard)" in text and "received 20" in text and " no " in text


def test_the_vehicle_filter_and_the_json() -> None:
    heard = [st("ingest", "a", 5, "v1", received=1), st("ingest", "a", 6, "v2", received=2)]
    table = rows({("ingest", "a")}, heard, vehicle="v2")
    assert [s.vehicle for s in table[0].statuses] == ["v2"]
    assert as_json(table) == {"services": [{"service": "ingest", "instance": "a", "alive": True, "statuses": [
        {"vehicle": "v2", "t_ns": 6, "version": "0.1", "counters": {"received": 2}}]}]}

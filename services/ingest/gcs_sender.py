"""Ingest's side of gcs_report.py: the estimates on the bus, rate-limited and encoded, written on the autopilot
link (a router forwards them to every ground station). Runs in Zenoh's callback thread; never raises into it."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from rssiloc.schemas.messages import Estimate
from rssiloc.services.ingest.gcs_report import EstimateReport
from rssiloc.services.ingest.packer import Packer
from rssiloc.services.runtime.bus.counters import Counters

log = logging.getLogger("rssiloc.ingest")
MODES = ("off", "statustext", "marker")
MAV_TYPE_GCS = 6  # marker: the STATUSTEXT and an ADSB_VEHICLE map marker


class LockedWriter:
    """One writer at a time on a link (the commander's thread and the bus's callbacks both write)."""

    def __init__(self, write: Callable[[bytes, Any], None]) -> None:
        self._write, self._lock = write, threading.Lock()

    def __call__(self, data: bytes, address: Any = None) -> None:
        with self._lock:
            self._write(data, address)


class GcsSender:
    """Estimates in (a bus callback), frames out through `packer` (ingest's source ids, signed on a signed link)."""

    def __init__(self, write: Callable[[bytes, Any], None], mode: str, site: str | None, packer: Packer,
                 counters: Counters) -> None:
        self.write, self.marker, self.counters, self.packer = write, mode == "marker", counters, packer
        self.report = EstimateReport(site=site)
        self.lock = threading.Lock()
        self.address: Any = None  # where the autopilot was last heard (a UDP link's peer; None: the link's own)

    def heard(self, msg: Any, sender: Any) -> None:
        """The link's peer, from an autopilot's HEARTBEAT (not a ground station's): where the reports go."""
        if sender is not None and msg.get_type() == "HEARTBEAT" and getattr(msg, "type", None) != MAV_TYPE_GCS:
            self.address = sender

    def on_estimate(self, _key: str, est: Estimate) -> None:
        try:
            with self.lock:
                for name, fields in self.report.on_estimate(est):
                    if name == "ADSB_VEHICLE" and not self.marker:
                        continue
                    self.write(self.packer.encode(name, fields), self.address)
                    self.counters.add(f"gcs_{name.lower()}")
        except Exception as exc:  # no autopilot heard yet (nowhere to send), a closed link: counted, never fatal
            self.counters.add("gcs_report_errors")
            log.debug("gcs report: %s: %s", type(exc).__name__, exc)

"""Ingest's publisher: decoder outputs onto the bus, and the status of each vehicle heard with the link's own
counters."""

from __future__ import annotations

from collections import Counter

from rssiloc import __version__
from rssiloc.schemas import keys
from rssiloc.schemas.messages import ServiceStatus
from rssiloc.services.ingest.commander import Commander
from rssiloc.services.ingest.decoder import Decoder, Output
from rssiloc.services.runtime.bus.zenoh_bus import Bus

SERVICE = "ingest"
NO_VEHICLE_YET = "unknown"  # status key before any vehicle has been heard (and no --vehicle given)


class Publisher:
    """Publishes decoder outputs and the status on the bus."""

    def __init__(self, bus: Bus, cache: int, instance: str, fixed_vehicle: str | None) -> None:
        self.bus = bus
        bus.set_cache("rssi", cache)  # --cache: the registry's rssi row, deeper or shallower on this bus
        self.instance = instance
        self.fixed_vehicle = fixed_vehicle

    def outputs(self, outs: list[Output]) -> None:
        """Samples and positions, each validated by the bus's encode like every message (the decoder's own checks
        are stricter than the schema's: a property test proves every decoder output passes the schema)."""
        for key, msg in outs:
            self.bus.publish(key, msg)

    def status(self, decoder: Decoder, commander: Commander | None = None,
               extra: dict[str, int] | None = None) -> None:
        link: Counter[str] = Counter()
        shared = list(commander.shared_counters().items()) if commander is not None else []
        for name, n in list(self.bus.counters.snapshot().items()) + list(decoder.shared.items()) + shared:
            link[name if name.startswith("link_") else f"link_{name}"] += n
        vids = decoder.vehicle_ids
        if commander is not None:
            vids += [vid for vid in commander.vehicle_ids if vid not in vids]
        for vid in vids or [self.fixed_vehicle or NO_VEHICLE_YET]:
            own = commander.counters(vid) if commander is not None else {}
            counters = {**link, **decoder.vehicle_counters(vid), **own, **(extra or {})}
            msg = ServiceStatus(decoder.newest_t_ns, vid, SERVICE, self.instance, counters, __version__)
            self.bus.publish(keys.status(vid, SERVICE), msg)

"""The browser map's state (`rssiloc view`'s `/state.json`): the latest of what the Foxglove map topics carry, as
one JSON document the page draws without further geometry, no I/O.

Entry: `MapState.on_message(msg)`, `snapshot()`: [lon, lat] degrees, metres, UNIX epoch ns; thread-safe.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import json
import math
import threading
from collections import OrderedDict
from typing import Any

from rssiloc.schemas.messages import Estimate, GuidancePlan, SimTruth, VehiclePosition
from rssiloc.services.runtime.foxglove.fix import color_hex
from rssiloc.services.runtime.foxglove.map import Track
from rssiloc.services.runtime.foxglove.region import circle_at, region_of

MAX_VEHICLES = 256  # as foxglove_map: 16 aircraft x 16 channels
MAX_ESTIMATES = 1024  # 16 channels x 4 methods x 2 sites x 8 vehicles; ~2 kB each, a 2 MB document at most
FORMAT = 1  # the document's version: grows only


def _r(x: float) -> float:
    return round(float(x), 7) + 0.0  # 1e-7 deg, as foxglove_geojson; + 0.0: never "-0.0"


def _num(x: float | None) -> float | None:
    """A finite number or None (JSON has no inf: a schema's `ge=0` lets one through)."""
    return x if x is not None and math.isfinite(x) else None


class MapState:
    """The state (module docstring). `fence`: a FeatureCollection text, or None; `basemap`: as the docstring says."""

    def __init__(self, fence: str | None = None, basemap: dict[str, Any] | None = None) -> None:
        self._fence = json.loads(fence) if fence is not None else None
        self._basemap = basemap
        self._lock = threading.Lock()
        self._vehicles: OrderedDict[str, dict[str, Any]] = OrderedDict()
        self._tracks: dict[str, Track] = {}
        self._estimates: OrderedDict[tuple[str, int, str, str], dict[str, Any]] = OrderedDict()
        self._seq = 0  # changes so far: the page redraws only when it moves
        self._cached: tuple[int, bytes] | None = None

    def _vehicle(self, vehicle: str) -> dict[str, Any]:
        got = self._vehicles.get(vehicle)
        if got is None:
            got = self._vehicles[vehicle] = {"vehicle": vehicle, "position": None, "plan": None, "truth": None}
            self._tracks[vehicle] = Track()
            while len(self._vehicles) > MAX_VEHICLES:
                gone, _ = self._vehicles.popitem(last=False)
                self._tracks.pop(gone, None)
        self._vehicles.move_to_end(vehicle)
        return got

    def on_message(self, msg: Any) -> bool:
        """Take one message; True when it changed the map."""
        with self._lock:
            if isinstance(msg, VehiclePosition):
                self._position(msg)
            elif isinstance(msg, Estimate):
                self._estimate(msg)
            elif isinstance(msg, GuidancePlan):
                self._plan(msg)
            elif isinstance(msg, SimTruth):
                self._truth(msg)
            else:
                return False
            self._seq += 1
            return True

    def _position(self, pos: VehiclePosition) -> None:
        entry = self._vehicle(pos.vehicle)
        entry["position"] = {"lon": _r(pos.lon), "lat": _r(pos.lat), "alt_m": pos.alt_m, "rel_alt_m": pos.rel_alt_m,
                             "heading_deg": pos.heading_deg, "t_ns": pos.t_ns}
        self._tracks[pos.vehicle].add(pos.lon, pos.lat)

    def _estimate(self, est: Estimate) -> None:
        ids = (est.vehicle, est.channel, est.site, est.method)
        region = region_of(est)
        self._estimates[ids] = {
            "vehicle": est.vehicle, "channel": est.channel, "site": est.site, "method": est.method,
            "lon": _r(est.lon), "lat": _r(est.lat), "t_ns": est.t_ns, "n_samples": est.n_samples,
            "radius95_m": _num(est.radius95_m), "ambiguous": est.ambiguous, "color": color_hex(est.method),
            "mirror": None if est.mirror_lon is None or est.mirror_lat is None or not est.ambiguous
            else [_r(est.mirror_lon), _r(est.mirror_lat)],
            "region": None if region is None else {"shape": region.shape, "semi_major_m": region.semi_major_m,
                                                   "semi_minor_m": region.semi_minor_m, "geometry": region.geometry}}
        self._estimates.move_to_end(ids)
        while len(self._estimates) > MAX_ESTIMATES:
            self._estimates.popitem(last=False)

    def _plan(self, plan: GuidancePlan) -> None:
        self._vehicle(plan.vehicle)["plan"] = {
            "state": plan.state, "reason": plan.reason, "channel": plan.channel, "found": list(plan.found),
            "radius95_m": _num(plan.radius95_m), "predicted_radius95_m": _num(plan.predicted_radius95_m),
            "t_ns": plan.t_ns,
            "waypoints": [{"lon": _r(w.lon), "lat": _r(w.lat), "rel_alt_m": w.rel_alt_m,
                           "loiter_radius_m": _num(w.loiter_radius_m)} for w in plan.waypoints]}

    def _truth(self, truth: SimTruth) -> None:
        loiter = None
        if truth.loiter_lat is not None and truth.loiter_lon is not None and truth.loiter_radius_m:
            loiter = circle_at(truth.loiter_lon, truth.loiter_lat, truth.loiter_radius_m)
        self._vehicle(truth.vehicle)["truth"] = {
            "transmitters": [{"channel": t.channel, "role": t.role, "lon": _r(t.lon), "lat": _r(t.lat)}
                             for t in truth.transmitters],
            "loiter": loiter}

    def snapshot(self) -> dict[str, Any]:
        """The document (module docstring); `found` on an estimate: its vehicle's planner marked its channel found."""
        with self._lock:
            return self._snapshot()

    def _snapshot(self) -> dict[str, Any]:
        vehicles = []
        for name, entry in self._vehicles.items():
            track = self._tracks[name]
            vehicles.append({**entry, "track": [[_r(x), _r(y)] for x, y in zip(track.lon, track.lat, strict=True)]})
        found = {(name, ch) for name, entry in self._vehicles.items() if entry["plan"] for ch in entry["plan"]["found"]}
        estimates = [{**e, "found": (e["vehicle"], e["channel"]) in found} for e in self._estimates.values()]
        return {"format": FORMAT, "seq": self._seq, "basemap": self._basemap, "fence": self._fence,
                "vehicles": vehicles, "estimates": estimates}

    def snapshot_json(self) -> bytes:
        """The document as compact JSON bytes (what /state.json serves), serialised once per change."""
        with self._lock:
            if self._cached is None or self._cached[0] != self._seq:
                text = json.dumps(self._snapshot(), separators=(",", ":"), allow_nan=False)
                self._cached = (self._seq, text.encode())
            return self._cached[1]

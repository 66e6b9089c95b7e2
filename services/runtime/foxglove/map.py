"""The map topics of a stream of rssiloc messages (foxglove_topics): one deriver shared by the recorder and `rssiloc
view`, so a recording and the live view show the same thing.

`MapTopics.on_message(msg)` takes a decoded, validated message and returns the MapMessages it yields (topic,
schema, payload bytes, source time); no I/O. foxglove.LocationFix and foxglove.GeoJSON come from foxglove-sdk (its
published schemas and protobuf encoders); rssiloc.RegionStats is JSON. The only state is per vehicle, bounded:
its track (at most MAX_TRACK_POINTS positions: a new point is kept once it is TRACK_SPACING_M from the last kept
one; at the cap every other point goes and the spacing doubles, so any flight fits, evenly thinned) and its last
position (where a plan's path starts); at most MAX_VEHICLES vehicles, the least recently heard forgotten first.
The track goes out as the whole flight so far (a LineString), at most once per TRACK_PERIOD_NS of source time: a
live map shows the newest track message only.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

from foxglove.messages import GeoJson, LocationFix

from rssiloc.schemas.messages import Estimate, GuidancePlan, SimTruth, VehiclePosition
from rssiloc.services.runtime.foxglove import topics
from rssiloc.services.runtime.foxglove.fix import color_hex, estimate_fix, vehicle_fix
from rssiloc.services.runtime.foxglove.geojson import GEOD, collection, feature, line, point
from rssiloc.services.runtime.foxglove.plot import SCHEMA_BYTES, region_stats
from rssiloc.services.runtime.foxglove.region import circle_at, region_of

MAX_TRACK_POINTS = 500  # ~13 kB of GeoJSON: cheap to send every few seconds for 50 vehicles
TRACK_SPACING_M = 5.0  # a fixed-wing at 20 m/s and 5 Hz moves 4 m per fix
TRACK_PERIOD_NS = 5_000_000_000  # the track snapshot at most every 5 s of source time (a recording grows ~3 kB/s)
MAX_VEHICLES = 256  # the estimator's track cap (16 aircraft x 16 channels)
TRACK_STYLE = {"color": "#1f77b4", "weight": 2, "opacity": 0.8}
LOITER_STYLE = {"color": "#9467bd", "weight": 2, "fillOpacity": 0.05, "dashArray": "4 4"}
PLAN_STYLE = {"color": "#ff7f0e", "weight": 3, "dashArray": "8 6"}


@dataclass(frozen=True)
class MapSchema:
    """An MCAP / Foxglove schema: `encoding` of the schema data, `message_encoding` of the payloads."""

    name: str
    encoding: str
    data: bytes
    message_encoding: str


def _sdk(schema: Any) -> MapSchema:
    return MapSchema(schema.name, schema.encoding, bytes(schema.data), schema.encoding)  # protobuf / protobuf


LOCATION_FIX = _sdk(LocationFix.get_schema())
GEOJSON = _sdk(GeoJson.get_schema())
REGION_STATS = MapSchema("rssiloc.RegionStats", "jsonschema", SCHEMA_BYTES, "json")


@dataclass(frozen=True)
class MapMessage:
    topic: str
    schema: MapSchema
    data: bytes
    t_ns: int  # the source time of the message it came from


@dataclass
class Track:
    """A vehicle's flight so far, thinned as the module docstring says (lon, lat in degrees)."""

    lon: list[float] = field(default_factory=list)
    lat: list[float] = field(default_factory=list)
    spacing_m: float = TRACK_SPACING_M
    sent_ns: int | None = None

    def add(self, lon: float, lat: float) -> None:
        if self.lon:
            _az, _back, dist = GEOD.inv(self.lon[-1], self.lat[-1], lon, lat)
            if dist < self.spacing_m:
                return
        self.lon.append(lon)
        self.lat.append(lat)
        if len(self.lon) > MAX_TRACK_POINTS:  # keep the first and every other one after it, and the newest
            self.lon, self.lat = [*self.lon[:-1:2], self.lon[-1]], [*self.lat[:-1:2], self.lat[-1]]
            self.spacing_m *= 2.0


def geojson_message(topic: str, text: str, t_ns: int) -> MapMessage:
    return MapMessage(topic, GEOJSON, GeoJson(geojson=text).encode(), t_ns)


class MapTopics:
    """The deriver (module docstring). `fence`: a FeatureCollection text to publish on /map/fence, or None."""

    def __init__(self, fence: str | None = None) -> None:
        self.fence = fence
        self._tracks: OrderedDict[str, Track] = OrderedDict()

    def fence_message(self, t_ns: int) -> MapMessage | None:
        return None if self.fence is None else geojson_message(topics.FENCE, self.fence, t_ns)

    def _track(self, vehicle: str) -> Track:
        track = self._tracks.get(vehicle)
        if track is None:
            track = self._tracks[vehicle] = Track()
            while len(self._tracks) > MAX_VEHICLES:
                self._tracks.popitem(last=False)
        self._tracks.move_to_end(vehicle)
        return track

    def on_message(self, msg: Any) -> list[MapMessage]:
        if isinstance(msg, VehiclePosition):
            return self._position(msg)
        if isinstance(msg, Estimate):
            return self._estimate(msg)
        if isinstance(msg, SimTruth):
            return self._truth(msg)
        if isinstance(msg, GuidancePlan):
            return [self._plan(msg)]
        return []

    def _position(self, pos: VehiclePosition) -> list[MapMessage]:
        out = [MapMessage(topics.position(pos.vehicle), LOCATION_FIX, vehicle_fix(pos).encode(), pos.t_ns)]
        track = self._track(pos.vehicle)
        track.add(pos.lon, pos.lat)
        if track.sent_ns is None or not 0 <= pos.t_ns - track.sent_ns < TRACK_PERIOD_NS:
            track.sent_ns = pos.t_ns
            moved = (track.lon[-1], track.lat[-1]) != (pos.lon, pos.lat)
            geometry = line(track.lon + [pos.lon] * moved, track.lat + [pos.lat] * moved)  # ends at the aircraft
            text = collection([feature(geometry, f"{pos.vehicle} track", TRACK_STYLE, vehicle=pos.vehicle)])
            out.append(geojson_message(topics.track(pos.vehicle), text, pos.t_ns))
        return out

    def _estimate(self, est: Estimate) -> list[MapMessage]:
        ids = (est.vehicle, est.channel, est.site, est.method)
        out = [MapMessage(topics.estimate(*ids), LOCATION_FIX, estimate_fix(est).encode(), est.t_ns)]
        region = region_of(est)
        if region is not None:
            colour = color_hex(est.method)
            style = {"color": colour, "weight": 2 if est.method == "ml" else 1, "fillColor": colour,
                     "fillOpacity": 0.15 if est.method == "ml" else 0.05}
            props = {"vehicle": est.vehicle, "channel": est.channel, "site": est.site, "method": est.method,
                     "t_ns": est.t_ns, "shape": region.shape, "radius95_m": est.radius95_m,
                     "ambiguous": est.ambiguous}
            features = [feature(region.geometry, f"{est.method} ch{est.channel} 95% region ({est.site})", style,
                                **props),
                        feature(point(est.lon, est.lat), f"{est.method} ch{est.channel} estimate ({est.site})", None,
                                role="estimate", **props)]
            if est.ambiguous and est.mirror_lat is not None and est.mirror_lon is not None:
                features.append(feature(point(est.mirror_lon, est.mirror_lat),
                                        f"{est.method} ch{est.channel} mirror candidate ({est.site})", None,
                                        role="mirror", **props))
            text = collection(features)
            out.append(geojson_message(topics.region95(*ids), text, est.t_ns))
            out.append(MapMessage(topics.stats(*ids), REGION_STATS, region_stats(est, region), est.t_ns))
        return out

    def _truth(self, truth: SimTruth) -> list[MapMessage]:
        out = []
        if truth.loiter_lat is not None and truth.loiter_lon is not None and truth.loiter_radius_m:
            circle = circle_at(truth.loiter_lon, truth.loiter_lat, truth.loiter_radius_m)
            if circle is not None:
                text = collection([feature(circle, "first loiter", LOITER_STYLE, vehicle=truth.vehicle,
                                           radius_m=truth.loiter_radius_m)])
                out.append(geojson_message(topics.loiter(truth.vehicle), text, truth.t_ns))
        points = [feature(point(t.lon, t.lat), f"{t.role} ch{t.channel} (truth)", None, role=t.role,
                          channel=t.channel) for t in truth.transmitters]
        out.append(geojson_message(topics.truth(truth.vehicle), collection(points), truth.t_ns))
        return out

    def _plan(self, plan: GuidancePlan) -> MapMessage:
        features = []
        lon = [w.lon for w in plan.waypoints]
        lat = [w.lat for w in plan.waypoints]
        track = self._tracks.get(plan.vehicle)
        if track is not None and track.lon and lon:  # the path starts at the aircraft
            lon, lat = [track.lon[-1], *lon], [track.lat[-1], *lat]
        if len(lon) >= 2:
            features.append(feature(line(lon, lat), f"{plan.vehicle} plan ({plan.state})", PLAN_STYLE,
                                    vehicle=plan.vehicle, state=plan.state, reason=plan.reason))
        for i, w in enumerate(plan.waypoints):
            features.append(feature(point(w.lon, w.lat), f"waypoint {i + 1}", None, rel_alt_m=w.rel_alt_m,
                                    loiter_radius_m=w.loiter_radius_m))
            circle = circle_at(w.lon, w.lat, w.loiter_radius_m)
            if circle is not None:
                features.append(feature(circle, f"waypoint {i + 1} loiter", PLAN_STYLE))
        return geojson_message(topics.plan(plan.vehicle), collection(features), plan.t_ns)

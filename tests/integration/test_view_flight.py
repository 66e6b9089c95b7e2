"""`rssiloc view` during a real flight: simulator -> ingest -> estimator -> view and recorder, each a process on a
loopback router. An independent Foxglove WebSocket client (tests/support/foxglove_ws.py: the `websockets` package
and the protobuf package, nothing of foxglove-sdk) connects mid-flight and receives the map topics; what it
receives equals what is on Zenoh. The recording of the same flight has foxglove.LocationFix and foxglove.GeoJSON
channels that decode, with the schemas the file itself carries.
"""

from __future__ import annotations

import json
import math
import socket
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory
from mcap.reader import make_reader

from rssiloc.schemas import keys
from rssiloc.schemas.messages import Estimate, VehiclePosition
from rssiloc.schemas.validation import decode
from rssiloc.services.runtime.bus.processes import Proc
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.foxglove import topics
from rssiloc.services.runtime.foxglove.geojson import CHI2_2_95, lonlat_offset
from tests.harness import LocalBus, free_port, local_bus
from tests.support.foxglove_ws import FoxgloveClient, Received
from tests.support.view_page import assert_track_and_region, get, render

# one worker for this module under make test's --dist loadgroup: otherwise each worker that ran one of its tests
# built the module-scoped flight (a pipeline flight beside the view server) again
pytestmark = [pytest.mark.integration, pytest.mark.timeout(180), pytest.mark.xdist_group("view-flight")]
DEG = 1e-7  # the tolerance: what the map shows is the estimate on Zenoh
FENCE = {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [
    [[29.30, 40.76], [29.42, 40.76], [29.42, 40.84], [29.30, 40.84], [29.30, 40.76]]]}}


@dataclass
class Flight:
    received: list[Received]
    estimates: list[Estimate]
    positions: list[VehiclePosition]
    mcap: Path
    subprotocol: str | None
    server_info: dict[str, Any]
    port: int
    view: Proc


def _enough(got: list[Received]) -> bool:
    """A vehicle fix, the track, and an estimate's fix with its region: what the Map panel needs."""
    schemas = {(r.topic.split("/")[-1] if "/estimate/" not in r.topic else "estimate", r.schema_name) for r in got}
    regions = {r.topic for r in got if r.topic.endswith("/region95")}
    return {("position", "foxglove.LocationFix"), ("track", "foxglove.GeoJSON"),
            ("estimate", "foxglove.LocationFix"), ("estimate", "foxglove.GeoJSON")} <= schemas and len(regions) > 0 \
        and sum(r.topic.endswith("/region95") for r in got) >= 3


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Flight]:
    tmp = tmp_path_factory.mktemp("view")
    fence = tmp / "fence.geojson"
    fence.write_text(json.dumps(FENCE))
    with local_bus(tmp) as bus:
        yield _fly(bus, tmp, fence)


def _fly(bus: LocalBus, tmp: Path, fence: Path) -> Flight:
    me = Bus(bus.session)
    estimates: list[Estimate] = []
    positions: list[VehiclePosition] = []
    lock = threading.Lock()

    def keep(_key: str, msg: Any) -> None:
        with lock:
            (estimates if isinstance(msg, Estimate) else positions).append(msg)

    me.subscribe(keys.estimate_all(), Estimate, keep)
    me.subscribe("rssiloc/*/position", VehiclePosition, keep)
    port, udp = free_port(), free_port(socket.SOCK_DGRAM)
    mcap = tmp / "flight.mcap"
    view = bus.start("view", "rssiloc", "view", "--port", str(port), "--fence", str(fence))
    recorder = bus.start("recorder", "rssiloc", "recorder", "--out", str(mcap), "--fence", str(fence))
    bus.start("estimator", "rssiloc", "estimator", "--site", "gcs", "--method", "ml", "--every", "50")
    bus.start("ingest", "rssiloc", "ingest", "--mavlink", f"udpin:127.0.0.1:{udp}")
    for name in ("view", "recorder", "estimator", "ingest"):
        bus.wait_alive(name)
    with FoxgloveClient(f"ws://127.0.0.1:{port}") as client:
        sim = bus.start("simulator", "rssiloc", "simulate", "--scenario", "demo", "--seed", "3", "--speed", "40",
                        "--duration", "500", "--mavlink", f"udpout:127.0.0.1:{udp}")
        received = client.collect(_enough, timeout=90.0)
        subprotocol, info = client.subprotocol, client.server_info
    assert sim.wait(60) == 0, sim.log()[-3000:]
    assert recorder.stop() == 0, recorder.log()[-3000:]
    assert view.running(), view.log()[-3000:]
    with lock:
        return Flight(received, list(estimates), list(positions), mcap, subprotocol, info, port, view)


def test_the_server_speaks_the_foxglove_protocol(flight: Flight) -> None:
    assert flight.subprotocol == "foxglove.sdk.v1"  # foxglove-sdk 0.30's; the client offered foxglove.websocket.v1 too
    assert flight.server_info["op"] == "serverInfo" and flight.server_info["name"].startswith("rssiloc view")
    rssiloc_topics = {r.topic for r in flight.received if not topics.is_map_topic(r.topic)}
    assert rssiloc_topics, "rssiloc's own messages are served too"


def _t_ns(fix: Any) -> int:
    return int(fix.timestamp.seconds) * 10**9 + int(fix.timestamp.nanos)


def _on_zenoh(estimates: list[Estimate], channel: int, method: str, t_ns: int) -> Estimate:
    matches = [e for e in estimates if (e.channel, e.method, e.t_ns) == (channel, method, t_ns)]
    assert matches, f"no Estimate of channel {channel} by {method} at t_ns {t_ns} on Zenoh"
    return matches[-1]


def test_estimate_fix_equals_the_estimate_on_zenoh(flight: Flight) -> None:
    fixes = [r for r in flight.received if "/estimate/" in r.topic and r.schema_name == "foxglove.LocationFix"]
    assert fixes
    for r in fixes:
        fix = r.decoded
        _, _map, _vehicle, _estimate, channel, _site, method = r.topic.split("/")
        est = _on_zenoh(flight.estimates, int(channel), method, _t_ns(fix))
        assert r.topic == topics.estimate(est.vehicle, est.channel, est.site, est.method)
        assert abs(fix.latitude - est.lat) <= DEG and abs(fix.longitude - est.lon) <= DEG
        cov = list(fix.position_covariance)
        assert est.cov_ee_m2 is not None and est.cov_en_m2 is not None and est.cov_nn_m2 is not None
        assert cov[0] == est.cov_ee_m2 and cov[1] == cov[3] == est.cov_en_m2 and cov[4] == est.cov_nn_m2
        kind = type(fix).PositionCovarianceType.Name(fix.position_covariance_type)
        assert kind == ("APPROXIMATED" if est.ambiguous else "KNOWN")


def _ring_checks(ring: list[list[float]], est: Estimate) -> None:
    """A closed counterclockwise ring, 1e-7 deg positions, on the 95% ellipse of the estimate's covariance."""
    assert ring[0] == ring[-1] and len(ring) >= 4
    assert all(round(v, 7) == v for p in ring for v in p)
    x, y = np.array([p[0] for p in ring]), np.array([p[1] for p in ring])
    assert float(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1])) > 0  # shoelace: counterclockwise (RFC 7946 right-hand)
    assert est.cov_ee_m2 is not None and est.cov_en_m2 is not None and est.cov_nn_m2 is not None
    cov = np.array([[est.cov_ee_m2, est.cov_en_m2], [est.cov_en_m2, est.cov_nn_m2]])
    for lon, lat in ring[:-1]:
        d = np.array(lonlat_offset(est.lon, est.lat, lon, lat))
        # on the chi-square 95% contour, to the rounding of its positions (1e-7 deg is ~1 cm)
        assert float(d @ np.linalg.solve(cov, d)) == pytest.approx(CHI2_2_95, rel=0.02)


def test_region_is_the_real_95_percent_ellipse(flight: Flight) -> None:
    regions = [r for r in flight.received if r.topic.endswith("/region95")]
    assert regions and all(r.schema_name == "foxglove.GeoJSON" for r in regions)
    for r in regions:
        doc = json.loads(r.decoded.geojson)
        assert doc["type"] == "FeatureCollection"
        feature, centre, *mirror = doc["features"]
        props = feature["properties"]
        est = _on_zenoh(flight.estimates, props["channel"], props["method"], props["t_ns"])
        lon, lat = centre["geometry"]["coordinates"]
        assert centre["properties"]["role"] == "estimate" and abs(lon - est.lon) <= DEG and abs(lat - est.lat) <= DEG
        assert len(mirror) == est.ambiguous
        if feature["properties"]["shape"] == "ellipse":
            assert feature["geometry"]["type"] == "Polygon"
            _ring_checks(feature["geometry"]["coordinates"][0], est)
        elif feature["properties"]["shape"] == "places":  # the posterior in pieces: a disc about each place
            assert est.region_places is not None and len(est.region_places) >= 2
            polys = feature["geometry"]["coordinates"]
            assert feature["geometry"]["type"] == "MultiPolygon" and len(polys) == len(est.region_places)
            for poly, place in zip(polys, est.region_places, strict=True):
                dist = [math.hypot(*lonlat_offset(place.lon, place.lat, lon, lat)) for lon, lat in poly[0]]
                assert max(abs(d - place.radius_m) for d in dist) < 0.05
        else:  # the mirror pair: each candidate drawn with their mean covariance
            assert feature["properties"]["shape"] == "mirror" and est.ambiguous
            assert feature["geometry"]["type"] == "MultiPolygon"


def test_vehicle_fix_and_track_follow_the_positions(flight: Flight) -> None:
    by_time = {p.t_ns: p for p in flight.positions}
    fixes = [r for r in flight.received if r.topic.endswith("/position") and topics.is_map_topic(r.topic)]
    assert fixes
    for r in fixes:
        fix = r.decoded
        pos = by_time[_t_ns(fix)]
        assert (fix.latitude, fix.longitude, fix.altitude) == (pos.lat, pos.lon, pos.alt_m)
        assert type(fix).PositionCovarianceType.Name(fix.position_covariance_type) == "UNKNOWN"
    track = [r for r in flight.received if r.topic.endswith("/track")][-1]
    line = json.loads(track.decoded.geojson)["features"][0]["geometry"]
    assert line["type"] == "LineString" and len(line["coordinates"]) >= 2
    near = min(math.hypot(*lonlat_offset(p.lon, p.lat, *line["coordinates"][-1])) for p in flight.positions)
    assert near < 1.0  # the track ends where the aircraft was


def _decoders(schemas: dict[int, Any]) -> dict[str, Any]:
    out = {}
    for schema in schemas.values():
        if schema.encoding == "protobuf":
            pool = descriptor_pool.DescriptorPool()
            for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                pool.Add(fd)
            out[schema.name] = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    return out


def test_the_recording_has_map_channels_that_decode(flight: Flight) -> None:
    with open(flight.mcap, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        classes = _decoders(summary.schemas)
        assert {"foxglove.LocationFix", "foxglove.GeoJSON"} <= set(classes)
        recorded: dict[str, Estimate] = {}  # by the map topic of its fix and its t_ns
        fixes, geojson, fence = [], 0, None
        for schema, channel, message in reader.iter_messages():
            if schema is not None and schema.name == "Estimate":
                est = decode(Estimate, message.data)
                recorded[f"{topics.estimate(est.vehicle, est.channel, est.site, est.method)}@{est.t_ns}"] = est
            elif topics.is_map_topic(channel.topic) and schema is not None and schema.encoding == "protobuf":
                assert channel.message_encoding == "protobuf"
                decoded = json_format.MessageToDict(classes[schema.name].FromString(message.data),
                                                    preserving_proto_field_name=True)
                if schema.name == "foxglove.GeoJSON":
                    geojson += 1
                    json.loads(decoded["geojson"])
                    if channel.topic == topics.FENCE:
                        fence = json.loads(decoded["geojson"])
                elif "/estimate/" in channel.topic:
                    fixes.append((f"{channel.topic}@{message.publish_time}", decoded))
    assert fixes and geojson
    for which, fix in fixes:
        est = recorded[which]
        assert abs(fix["latitude"] - est.lat) <= DEG and abs(fix["longitude"] - est.lon) <= DEG
    assert fence is not None and fence["features"][0]["geometry"] == FENCE["geometry"]


def test_the_browser_map_shows_the_flight(flight: Flight, tmp_path: Path) -> None:
    """The page on the view's port, after the flight (the view runs on): its state is the flight's newest estimates
    and its track, and headless Chromium draws the track and an ml region (screenshot in tmp_path)."""
    doc = json.loads(get(flight.port, "/state.json")[2])
    (v1,) = doc["vehicles"]
    assert len(v1["track"]) >= 20 and doc["fence"]["features"][0]["geometry"] == FENCE["geometry"]
    last = flight.positions[-1]
    assert abs(v1["position"]["lat"] - last.lat) <= DEG and abs(v1["position"]["lon"] - last.lon) <= DEG
    for e in doc["estimates"]:  # an estimate on Zenoh, no older than the newest of its id the test had seen
        est = _on_zenoh(flight.estimates, e["channel"], e["method"], e["t_ns"])
        assert abs(e["lat"] - est.lat) <= DEG and abs(e["lon"] - est.lon) <= DEG
        assert e["t_ns"] == max(x.t_ns for x in flight.estimates if (x.channel, x.method) == (est.channel, est.method))
    assert any(e["method"] == "ml" and e["region"] is not None for e in doc["estimates"])
    got, page = render(flight.port, flight.view, tmp_path)
    assert_track_and_region(got, page, min_track_points=10)

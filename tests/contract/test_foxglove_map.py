"""The map topics' contract: foxglove.LocationFix with the estimate's ENU covariance and its type; GeoJSON per RFC
7946 (closed counterclockwise rings, 1e-7 deg positions, cut at the antimeridian) whose 95% region is the real one
(closed forms: the chi-square contour of the covariance; the mirror pair's mean covariance recovered exactly); the
track bounded; the fence reader and the view's hub never raise on any input (hypothesis)."""

from __future__ import annotations

import contextlib
import json
import logging
import math
from typing import Any

import foxglove
import numpy as np
import pytest
from foxglove.messages import LocationFixPositionCovarianceType as CovType
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rssiloc.schemas.messages import (
    MESSAGES,
    Estimate,
    GuidancePlan,
    RegionPlace,
    SimTruth,
    TransmitterTruth,
    VehiclePosition,
    Waypoint,
)
from rssiloc.schemas.validation import encode
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.bus.zenoh_bus import encoding_for
from rssiloc.services.runtime.foxglove import map as foxglove_map
from rssiloc.services.runtime.foxglove import topics
from rssiloc.services.runtime.foxglove.fence import fence_geojson
from rssiloc.services.runtime.foxglove.fix import estimate_covariance
from rssiloc.services.runtime.foxglove.geojson import (
    CHI2_2_95,
    ellipse_offsets,
    line,
    lonlat_offset,
    offsets_to_lonlat,
    polygon,
)
from rssiloc.services.runtime.foxglove.map import MAX_TRACK_POINTS, MapTopics
from rssiloc.services.runtime.foxglove.region import region_of
from rssiloc.services.view.hub import ViewHub
from tests.support.message_strategies import json_values, message

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
FUZZ_EACH = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])  # x 10 classes
T0 = 1_714_554_000_000_000_000
COV = np.array([[900.0, 300.0], [300.0, 400.0]])


def est(**kw: Any) -> Estimate:
    base: dict[str, Any] = {"t_ns": T0, "vehicle": "v1", "channel": 0, "site": "gcs", "method": "ml", "lat": 40.8,
                            "lon": 29.36, "n_samples": 500}
    return Estimate(**{**base, **kw})


def mahalanobis(lon0: float, lat0: float, ring: list[list[float]], cov: np.ndarray) -> np.ndarray:
    d = np.array([lonlat_offset(lon0, lat0, lon, lat) for lon, lat in ring[:-1]])
    return np.einsum("ij,jk,ik->i", d, np.linalg.inv(cov), d)


def ccw(ring: list[list[float]]) -> bool:
    x, y = np.array(ring).T
    return float(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1])) > 0


@pytest.mark.parametrize("lat", [0.0, 40.8, -62.0, 85.0])
def test_ellipse_is_the_chi_square_contour_at_any_latitude(lat: float) -> None:
    e = est(lat=lat, cov_ee_m2=COV[0, 0], cov_en_m2=COV[0, 1], cov_nn_m2=COV[1, 1])
    region = region_of(e)
    assert region is not None and region.shape == "ellipse" and region.geometry["type"] == "Polygon"
    ring = region.geometry["coordinates"][0]
    assert ring[0] == ring[-1] and ccw(ring) and all(round(v, 7) == v for p in ring for v in p)
    np.testing.assert_allclose(mahalanobis(e.lon, e.lat, ring, COV), CHI2_2_95, rtol=1e-3)  # 1e-7 deg rounding
    lam = np.linalg.eigvalsh(COV)
    assert region.semi_major_m == pytest.approx(math.sqrt(CHI2_2_95 * lam[1]))
    assert region.semi_minor_m == pytest.approx(math.sqrt(CHI2_2_95 * lam[0]))


def test_the_mirror_pair_is_drawn_with_the_candidates_mean_covariance() -> None:
    c1, cm = np.array([[400.0, 50.0], [50.0, 100.0]]), np.array([[300.0, -40.0], [-40.0, 150.0]])
    mirror_lon, mirror_lat = 29.3650, 40.8010
    d = np.array(lonlat_offset(29.36, 40.8, mirror_lon, mirror_lat))
    mix = 0.5 * (c1 + cm + np.outer(d, d))  # what ml reports (fit.py)
    e = est(cov_ee_m2=mix[0, 0], cov_en_m2=mix[0, 1], cov_nn_m2=mix[1, 1], ambiguous=True, mirror_lat=mirror_lat,
            mirror_lon=mirror_lon)
    region = region_of(e)
    assert region is not None and region.shape == "mirror" and region.geometry["type"] == "MultiPolygon"
    here, there = (p[0] for p in region.geometry["coordinates"])
    mean = 0.5 * (c1 + cm)
    np.testing.assert_allclose(mahalanobis(e.lon, e.lat, here, mean), CHI2_2_95, rtol=1e-3)
    np.testing.assert_allclose(mahalanobis(mirror_lon, mirror_lat, there, mean), CHI2_2_95, rtol=1e-3)
    assert ccw(here) and ccw(there)


def test_a_region_in_places_is_a_disc_about_each_place_and_one_place_keeps_the_ellipse() -> None:
    places = (RegionPlace(lat=40.8, lon=29.36, mass=0.6, radius_m=80.0),
              RegionPlace(lat=40.803, lon=29.365, mass=0.3, radius_m=50.0))
    e = est(cov_ee_m2=COV[0, 0], cov_en_m2=COV[0, 1], cov_nn_m2=COV[1, 1], radius95_m=400.0, region_pieces=2,
            region_places=places)
    region = region_of(e)
    assert region is not None and region.shape == "places" and region.geometry["type"] == "MultiPolygon"
    assert len(region.geometry["coordinates"]) == 2
    for poly, place in zip(region.geometry["coordinates"], places, strict=True):
        dist = [math.hypot(*lonlat_offset(place.lon, place.lat, lon, lat)) for lon, lat in poly[0]]
        assert max(abs(r - place.radius_m) for r in dist) < 0.02 and ccw(poly[0])
    assert region.semi_major_m == region.semi_minor_m == 80.0  # the most probable place's
    one = region_of(est(cov_ee_m2=COV[0, 0], cov_en_m2=COV[0, 1], cov_nn_m2=COV[1, 1], region_places=places[:1]))
    assert one is not None and one.shape == "ellipse"
    # a place too wide to draw: the other rules decide, never an error
    wide = (places[0], RegionPlace(lat=40.9, lon=29.4, mass=0.3, radius_m=1e300))
    fallback = region_of(est(cov_ee_m2=COV[0, 0], cov_en_m2=COV[0, 1], cov_nn_m2=COV[1, 1], region_places=wide))
    assert fallback is not None and fallback.shape == "ellipse"


def test_radius_only_is_a_circle_and_nothing_is_no_region() -> None:
    region = region_of(est(radius95_m=120.0))
    assert region is not None and region.shape == "circle"
    ring = region.geometry["coordinates"][0]
    dist = [math.hypot(*lonlat_offset(29.36, 40.8, lon, lat)) for lon, lat in ring]
    assert max(abs(r - 120.0) for r in dist) < 0.02 and ccw(ring)
    assert region_of(est()) is None
    assert region_of(est(radius95_m=1e300)) is None  # not drawable: no region, never an error


def test_covariance_type() -> None:
    cov, kind = estimate_covariance(est(cov_ee_m2=9.0, cov_en_m2=1.0, cov_nn_m2=4.0))
    assert (cov, kind) == ([9.0, 1.0, 0.0, 1.0, 4.0, 0.0, 0.0, 0.0, 0.0], CovType.Known)
    _cov, kind = estimate_covariance(est(cov_ee_m2=9.0, cov_en_m2=1.0, cov_nn_m2=4.0, ambiguous=True))
    assert kind == CovType.Approximated  # a mixture's second moment, not a Gaussian
    cov, kind = estimate_covariance(est(radius95_m=100.0))
    assert kind == CovType.Approximated and cov[0] == cov[4] == pytest.approx(100.0**2 / CHI2_2_95)
    assert estimate_covariance(est()) == ([0.0] * 9, CovType.Unknown)


def test_polygon_and_line_are_cut_at_the_antimeridian() -> None:
    offsets = ellipse_offsets(COV * 1e4)
    assert offsets is not None
    lon, lat = offsets_to_lonlat(179.99, -16.5, *offsets)  # Fiji: the ellipse straddles 180
    g = polygon(lon, lat)
    assert g["type"] == "MultiPolygon" and len(g["coordinates"]) == 2
    for (ring,) in g["coordinates"]:
        assert ring[0] == ring[-1] and ccw(ring) and all(-180.0 <= p[0] <= 180.0 for p in ring)
    assert {max(p[0] for p in g["coordinates"][0][0]), min(p[0] for p in g["coordinates"][1][0])} == {180.0, -180.0}
    ml = line([179.9, -179.9], [10.0, 10.2])
    assert ml["type"] == "MultiLineString"
    assert ml["coordinates"] == [[[179.9, 10.0], [180.0, 10.1]], [[-180.0, 10.1], [-179.9, 10.2]]]


def test_track_is_bounded_and_ends_at_the_aircraft() -> None:
    maps = MapTopics()
    tracks = []
    for i in range(5_000):  # 1.4 hours at 1 Hz along a 20 m/s line: 10x the points a snapshot may hold
        pos = VehiclePosition(T0 + i * 10**9, "v1", 40.0 + i * 1.8e-4, 29.0, 150.0, 100.0)
        tracks += [m for m in maps.on_message(pos) if m.topic == topics.track("v1")]
    assert len(tracks) == 5_000 // 5  # one snapshot per 5 s of source time
    last = json.loads(foxglove_geojson_text(tracks[-1].data))["features"][0]["geometry"]["coordinates"]
    at = (tracks[-1].t_ns - T0) // 10**9  # the aircraft when the last snapshot went out
    assert len(last) <= MAX_TRACK_POINTS + 1 and last[0] == [29.0, 40.0]
    assert last[-1] == [29.0, round(40 + at * 1.8e-4, 7)]


def _geojson_class() -> Any:
    """foxglove.GeoJSON from the schema foxglove-sdk publishes (its FileDescriptorSet), with the protobuf package."""
    pool = descriptor_pool.DescriptorPool()
    for fd in descriptor_pb2.FileDescriptorSet.FromString(foxglove_map.GEOJSON.data).file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.GeoJSON"))


GEOJSON_CLASS = _geojson_class()


def foxglove_geojson_text(data: bytes) -> str:
    return str(GEOJSON_CLASS.FromString(data).geojson)


def test_truth_plan_and_fence_topics(tmp_path: Any) -> None:
    fence = tmp_path / "fence.json"
    fence.write_text(json.dumps({"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {},
                     "geometry": {"type": "Polygon", "coordinates": [[[29, 40], [30, 40], [30, 41], [29, 40]]]}}]}))
    maps = MapTopics(fence_geojson(fence))
    fence_msg = maps.fence_message(T0)
    assert fence_msg is not None and fence_msg.topic == topics.FENCE
    truth = SimTruth(T0, "v1", "demo", 1, (TransmitterTruth(0, "target", 40.8, 29.36, 2.0, -55.0, 100.0, 2.5, 4.0),),
                     40.79, 29.35, 250.0, T0, T0 + 1)
    out = {m.topic: json.loads(foxglove_geojson_text(m.data)) for m in maps.on_message(truth)}
    assert set(out) == {topics.loiter("v1"), topics.truth("v1")}
    assert out[topics.truth("v1")]["features"][0]["geometry"] == {"type": "Point", "coordinates": [29.36, 40.8]}
    plan = GuidancePlan(T0, "v1", "advisory", (Waypoint(40.80, 29.37, 100.0, 60.0), Waypoint(40.81, 29.37, 100.0)))
    (m,) = maps.on_message(plan)
    kinds = [f["geometry"]["type"] for f in json.loads(foxglove_geojson_text(m.data))["features"]]
    assert m.topic == topics.plan("v1") and kinds == ["LineString", "Point", "Polygon", "Point"]


@pytest.mark.parametrize("bad", [b"", b"[]", b'{"type": "Point", "coordinates": [1, 2]}', b"\xff",
                                 b'{"type": "Polygon", "coordinates": [[[0, 0], [1, 1], [0, 0]]]}',
                                 b'{"type": "Polygon", "coordinates": [[[0, 0], [1, 91], [2, 0], [0, 0]]]}'])
def test_fence_reader_refuses_with_one_line(tmp_path: Any, bad: bytes) -> None:
    path = tmp_path / "f.json"
    path.write_bytes(bad)
    with pytest.raises(ValueError, match=r"^--fence .*") as info:
        fence_geojson(path)
    assert "\n" not in str(info.value)


@FUZZ
@given(doc=json_values)
def test_fence_reader_raises_only_value_error(tmp_path_factory: pytest.TempPathFactory, doc: Any) -> None:
    path = tmp_path_factory.mktemp("fence") / "f.json"
    path.write_text(json.dumps(doc))
    with contextlib.suppress(ValueError):  # a fence, or one line saying why not
        json.loads(fence_geojson(path))


@pytest.mark.parametrize("cls", [VehiclePosition, Estimate, SimTruth, GuidancePlan], ids=lambda c: c.__name__)
@FUZZ
@given(data=st.data())
def test_any_valid_message_derives_decodable_map_messages(cls: type, data: st.DataObject) -> None:
    msg = data.draw(message(cls))
    for out in MapTopics().on_message(msg):
        assert topics.is_map_topic(out.topic)
        if out.schema is foxglove_map.GEOJSON:
            json.loads(foxglove_geojson_text(out.data))
        elif out.schema is foxglove_map.REGION_STATS:
            assert json.loads(out.data)["t_ns"] == msg.t_ns


@pytest.mark.parametrize("cls", MESSAGES, ids=lambda c: c.__name__)
@FUZZ_EACH
@given(data=st.data())
def test_the_view_hub_never_raises(cls: type, data: st.DataObject) -> None:
    """Any payload under any message's encoding: forwarded when valid, else one counted rejection."""
    counters = Counters(logging.getLogger("test"))
    hub = ViewHub(foxglove.Context(), counters, MapTopics())
    valid = data.draw(st.booleans())
    payload = encode(data.draw(message(cls))) if valid else data.draw(
        st.binary(max_size=64) | json_values.map(lambda v: json.dumps(v).encode()))
    key = data.draw(st.sampled_from(["rssiloc/v1/rssi/0", "rssiloc/v1/position", "rssiloc/v1/estimate/0/gcs"]))
    sent = hub.handle(key, str(encoding_for(cls)), payload)
    assert (sent > 0) != (counters.rejected_total() == 1)  # forwarded, or rejected once
    assert sent == 0 or counters["received"] == 1


def test_the_view_advertises_a_bounded_set_of_topics(monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 24 item 7: 3,000 vehicle ids on the bus advertised 12,015 topics to every client; past MAX_TOPICS the
    topic published longest ago is closed, so the newest vehicles are the ones shown."""
    from rssiloc.services.view import hub as hub_module

    monkeypatch.setattr(hub_module, "MAX_TOPICS", 40)
    counters = Counters(logging.getLogger("test"))
    hub = ViewHub(foxglove.Context(), counters, MapTopics())
    for k in range(100):
        pos = VehiclePosition(t_ns=1_750_000_000 * 10**9, vehicle=f"v{k}", lat=35.7, lon=-78.6, alt_m=140.0,
                              rel_alt_m=40.0)
        hub.handle(f"rssiloc/v{k}/position", str(encoding_for(VehiclePosition)), encode(pos))
    assert hub.topics == 40 and counters["evicted_topics"] > 0
    assert hub.handle("rssiloc/v99/position", str(encoding_for(VehiclePosition)), encode(pos)) > 0

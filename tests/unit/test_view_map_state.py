"""The browser map's state (services/view/map_state.py): what /state.json says of positions, estimates and their 95%
regions (closed forms: the chi-square contour of the covariance, the circle of radius95_m), plans and the found
state, the fence; bounded; JSON with no NaN/inf; and the front door's subprotocol rewriting (services/view/front.py),
pure functions on the request and answer heads."""

from __future__ import annotations

import json
import math
import socket

import numpy as np
import pytest
from pyproj import Geod

from rssiloc.schemas.messages import (
    Calibration,
    Estimate,
    GuidancePlan,
    SimTruth,
    TransmitterTruth,
    VehiclePosition,
    Waypoint,
)
from rssiloc.services.runtime.foxglove.fix import color_hex
from rssiloc.services.runtime.foxglove.geojson import CHI2_2_95, collection, feature, lonlat_offset, point
from rssiloc.services.view import front, map_state
from rssiloc.services.view.map_state import MapState

pytestmark = pytest.mark.timeout(30)
GEOD = Geod(ellps="WGS84")
T0 = 1_700_000_000_000_000_000


def pos(t_s: float, lon: float, lat: float, vehicle: str = "v1") -> VehiclePosition:
    return VehiclePosition(t_ns=T0 + int(t_s * 1e9), vehicle=vehicle, lat=lat, lon=lon, alt_m=120.0, rel_alt_m=60.0,
                           heading_deg=90.0)


def est(channel: int = 0, method: str = "ml", **kw: object) -> Estimate:
    fields: dict[str, object] = {"t_ns": T0, "vehicle": "v1", "channel": channel, "site": "gcs", "method": method,
                                 "lat": 60.0, "lon": 25.0, "n_samples": 100, **kw}
    return Estimate(**fields)  # type: ignore[arg-type]


def test_a_position_gives_the_vehicle_and_its_track() -> None:
    state = MapState()
    assert state.on_message(pos(0, 25.0, 60.0))
    assert state.on_message(pos(1, 25.0, 60.00001))  # ~1 m on: under the track's 5 m spacing, not a track point
    assert state.on_message(pos(2, 25.0, 60.001))  # ~111 m on
    doc = state.snapshot()
    (v1,) = doc["vehicles"]
    assert v1["vehicle"] == "v1" and v1["position"]["lat"] == 60.001 and v1["position"]["heading_deg"] == 90.0
    assert v1["position"]["t_ns"] == T0 + 2_000_000_000
    assert v1["track"] == [[25.0, 60.0], [25.0, 60.001]]
    assert doc["estimates"] == [] and doc["fence"] is None and doc["format"] == map_state.FORMAT


def test_an_estimate_region_is_the_95_percent_ellipse_of_its_covariance() -> None:
    state = MapState()
    cov = np.array([[400.0, 120.0], [120.0, 900.0]])
    state.on_message(est(cov_ee_m2=cov[0, 0], cov_en_m2=cov[0, 1], cov_nn_m2=cov[1, 1], radius95_m=80.0))
    (e,) = state.snapshot()["estimates"]
    assert (e["lon"], e["lat"], e["radius95_m"], e["found"], e["color"]) == (25.0, 60.0, 80.0, False, color_hex("ml"))
    region = e["region"]
    assert region["shape"] == "ellipse" and region["geometry"]["type"] == "Polygon"
    lam = np.linalg.eigvalsh(cov)  # closed form: the semi-axes are sqrt(chi2 * eigenvalue)
    assert region["semi_major_m"] == pytest.approx(math.sqrt(CHI2_2_95 * lam[1]), rel=1e-9)
    assert region["semi_minor_m"] == pytest.approx(math.sqrt(CHI2_2_95 * lam[0]), rel=1e-9)
    ring = region["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1] and len(ring) > 10
    for lon, lat in ring[:-1]:
        d = np.array(lonlat_offset(25.0, 60.0, lon, lat))
        assert float(d @ np.linalg.solve(cov, d)) == pytest.approx(CHI2_2_95, rel=0.01)  # 1e-7 deg rounding


def test_radius_only_is_a_circle_and_neither_is_no_region() -> None:
    state = MapState()
    state.on_message(est(channel=1, radius95_m=250.0))
    state.on_message(est(channel=2))
    by_channel = {e["channel"]: e for e in state.snapshot()["estimates"]}
    circle = by_channel[1]["region"]
    assert circle["shape"] == "circle" and circle["semi_major_m"] == 250.0
    for lon, lat in circle["geometry"]["coordinates"][0]:
        _az, _back, dist = GEOD.inv(25.0, 60.0, lon, lat)
        assert dist == pytest.approx(250.0, abs=0.05)  # 1e-7 deg is ~1 cm
    assert by_channel[2]["region"] is None and by_channel[2]["radius95_m"] is None


def test_an_ambiguous_estimate_shows_both_candidates() -> None:
    state = MapState()
    # the mirror ~111 m east: the pair's second moment holds (111 m)^2 / 2 east of each candidate's own covariance
    state.on_message(est(cov_ee_m2=20000.0, cov_en_m2=0.0, cov_nn_m2=500.0, ambiguous=True, mirror_lat=60.0,
                         mirror_lon=25.002))
    (e,) = state.snapshot()["estimates"]
    assert e["ambiguous"] and e["mirror"] == [25.002, 60.0]
    assert e["region"]["shape"] == "mirror" and len(e["region"]["geometry"]["coordinates"]) == 2


def test_newer_estimates_replace_older_ones_per_id() -> None:
    state = MapState()
    state.on_message(est(radius95_m=300.0))
    state.on_message(est(radius95_m=100.0, lat=60.0005))
    state.on_message(est(method="svd", radius95_m=400.0))
    got = {(e["method"], e["radius95_m"], e["lat"]) for e in state.snapshot()["estimates"]}
    assert got == {("ml", 100.0, 60.0005), ("svd", 400.0, 60.0)}


def test_the_plan_and_the_found_state() -> None:
    state = MapState()
    state.on_message(est(channel=0, radius95_m=15.0))
    state.on_message(est(channel=3, radius95_m=90.0))
    plan = GuidancePlan(t_ns=T0, vehicle="v1", state="found", found=(0,), channel=3, radius95_m=90.0,
                        waypoints=(Waypoint(lat=60.001, lon=25.001, rel_alt_m=50.0, loiter_radius_m=30.0),))
    state.on_message(plan)
    doc = state.snapshot()
    assert {e["channel"]: e["found"] for e in doc["estimates"]} == {0: True, 3: False}
    got = doc["vehicles"][0]["plan"]
    assert got["state"] == "found" and got["found"] == [0] and got["channel"] == 3
    assert got["waypoints"] == [{"lon": 25.001, "lat": 60.001, "rel_alt_m": 50.0, "loiter_radius_m": 30.0}]
    assert doc["vehicles"][0]["position"] is None  # a plan before any position: the vehicle, with no fix yet


def test_truth_and_fence() -> None:
    fence = collection([feature({"type": "Polygon", "coordinates": [[[25, 60], [25.01, 60], [25.01, 60.01],
                                                                      [25, 60]]]}, "fence")])
    basemap = {"url": "tiles/{z}/{x}/{y}", "attribution": "tiles: x", "min_zoom": 0, "max_zoom": 19}
    state = MapState(fence, basemap)
    tx = TransmitterTruth(channel=0, role="target", lat=60.002, lon=25.003, height_m=2.0, p0_dbm=-40.0, d0_m=100.0,
                          n=2.2, sigma_db=4.0)
    state.on_message(SimTruth(t_ns=T0, vehicle="v1", scenario="demo", seed=3, transmitters=(tx,), loiter_lat=60.0,
                              loiter_lon=25.0, loiter_radius_m=150.0))
    doc = state.snapshot()
    assert doc["fence"] == json.loads(fence) and doc["basemap"] == basemap
    truth = doc["vehicles"][0]["truth"]
    assert truth["transmitters"] == [{"channel": 0, "role": "target", "lon": 25.003, "lat": 60.002}]
    assert truth["loiter"]["type"] == "Polygon"


def test_other_messages_change_nothing() -> None:
    state = MapState()
    before = state.snapshot_json()
    cal = Calibration(t_ns=T0, vehicle="v1", channel=0, p0_dbm=-40.0, d0_m=100.0, n=2.0, sigma_db=4.0, n_samples=9,
                      source="first-loiter")
    assert not state.on_message(cal)
    assert state.snapshot_json() is before  # served from the cache: nothing changed


def test_bounded(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(map_state, "MAX_ESTIMATES", 3)
    monkeypatch.setattr(map_state, "MAX_VEHICLES", 2)
    state = MapState()
    for ch in range(5):
        state.on_message(est(channel=ch, radius95_m=10.0))
    for i, v in enumerate(("a", "b", "c")):
        state.on_message(pos(i, 25.0, 60.0, vehicle=v))
    doc = state.snapshot()
    assert [e["channel"] for e in doc["estimates"]] == [2, 3, 4]  # the least recently updated go first
    assert [v["vehicle"] for v in doc["vehicles"]] == ["b", "c"]


def test_the_json_is_strict_and_cached_per_change() -> None:
    state = MapState()
    state.on_message(est(radius95_m=math.inf))  # a schema's ge=0 lets inf through; JSON has none
    first = state.snapshot_json()
    doc = json.loads(first, parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))
    assert doc["estimates"][0]["radius95_m"] is None and doc["estimates"][0]["region"] is None
    assert state.snapshot_json() is first
    state.on_message(pos(0, 25.0, 60.0))
    assert json.loads(state.snapshot_json())["seq"] == doc["seq"] + 1


def test_points_are_rounded_as_the_geojson_topics() -> None:
    state = MapState()
    state.on_message(pos(0, 25.123456789, -0.0000000001))
    p = state.snapshot()["vehicles"][0]["position"]
    assert [p["lon"], p["lat"]] == point(25.123456789, -0.0000000001)["coordinates"] == [25.1234568, 0.0]
    assert math.copysign(1.0, p["lat"]) == 1.0  # never "-0.0"


# --- the front door's subprotocols (services/view/front.py) -------------------------------------------------------

def test_offered_splits_every_header_value() -> None:
    assert front.offered(["foxglove.sdk.v1, foxglove.websocket.v1", " x "]) == [
        "foxglove.sdk.v1", "foxglove.websocket.v1", "x"]
    assert front.offered([]) == []


@pytest.mark.parametrize(("names", "to_sdk", "alias"), [
    (["foxglove.websocket.v1"], ["foxglove.sdk.v1"], "foxglove.websocket.v1"),  # Lichtblick, @foxglove/ws-protocol
    (["foxglove.sdk.v1", "foxglove.websocket.v1"], ["foxglove.sdk.v1", "foxglove.websocket.v1"], None),
    (["foxglove.sdk.v1.1"], ["foxglove.sdk.v1.1"], None),
    (["other"], ["other"], None),  # the SDK says no, as it would directly
    ([], [], None),
])
def test_negotiate(names: list[str], to_sdk: list[str], alias: str | None) -> None:
    assert front.negotiate(names) == (to_sdk, alias)


def test_upgrade_head_replaces_only_the_subprotocol() -> None:
    head = front.upgrade_head("GET / HTTP/1.1", [("Host", "h:1"), ("Sec-WebSocket-Protocol", "foxglove.websocket.v1"),
                                                 ("Sec-WebSocket-Key", "k=="), ("sec-websocket-protocol", "x")],
                              ["foxglove.sdk.v1"])
    assert head == (b"GET / HTTP/1.1\r\nHost: h:1\r\nSec-WebSocket-Key: k==\r\n"
                    b"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n")
    assert b"Protocol" not in front.upgrade_head("GET / HTTP/1.1", [("Host", "h")], [])


def test_answer_head_renames_the_chosen_subprotocol() -> None:
    head = (b"HTTP/1.1 101 Switching Protocols\r\nconnection: Upgrade\r\nsec-websocket-accept: abc=\r\n"
            b"sec-websocket-protocol: foxglove.sdk.v1")
    got = front.answer_head(head, "foxglove.websocket.v1")
    assert got == (b"HTTP/1.1 101 Switching Protocols\r\nconnection: Upgrade\r\nsec-websocket-accept: abc=\r\n"
                   b"Sec-WebSocket-Protocol: foxglove.websocket.v1")
    assert front.answer_head(head, None) is head


def test_bind_family() -> None:
    assert front.bind_family("127.0.0.1", 0) == socket.AF_INET and front.bind_family("::1", 0) == socket.AF_INET6
    assert front.bind_family("localhost", 0) == socket.AF_INET  # when it has an IPv4 address, as here
    assert front.bind_family("0.0.0.0", 0) == socket.AF_INET


@pytest.mark.parametrize(("path", "want"), [
    ("/tiles/0/0/0", (0, 0, 0)), ("/tiles/3/7/5.png", (3, 7, 5)), ("/tiles/3/8/5", None), ("/tiles/3/1/-1", None),
    ("/tiles/23/0/0", None), ("/tiles/a/0/0", None), ("/tiles/1/0", None), ("/x/1/0/0", None),
])
def test_tile_address(path: str, want: tuple[int, int, int] | None) -> None:
    assert front.tile_address(path) == want


def test_image_type_serves_images_only() -> None:
    assert front.image_type(b"\x89PNG\r\n\x1a\n....") == "image/png"
    assert front.image_type(b"\xff\xd8\xff\xe0") == "image/jpeg"
    assert front.image_type(b"RIFF\x00\x00\x00\x00WEBPVP8 ") == "image/webp"
    assert front.image_type(b"<html>") is None and front.image_type(b"") is None

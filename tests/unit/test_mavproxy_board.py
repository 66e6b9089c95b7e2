"""The MAVProxy module's board (services/mavproxy/board.py) and the map objects it gives MAVProxy's slipmap
(services/mavproxy/module.py, MAVProxy's own SlipCircle / SlipLabel)."""

from __future__ import annotations

import pytest

from rssiloc.services.mavproxy.board import EstimateBoard, Heard
from rssiloc.services.runtime.mavlink.gcs_wire import ICAO_BASE

LINE = "RSSI ch2 35.728067,-78.697304 r95 18m"


def test_a_line_then_its_marker_is_one_estimate() -> None:
    board = EstimateBoard()
    up = board.on_statustext(255, LINE, 10.0)
    assert up is not None and up.moved_m is None
    assert up.line() == "rssiloc ch2 (sysid 255): 35.728067,-78.697304 r95 18 m (new)"
    # the marker ingest sends with it: the same place to 1e-7 deg, so no second line
    assert board.on_marker(255, ICAO_BASE + 2, 357280671, -786973040, 10.1) is None
    assert board.on_statustext(255, LINE, 15.0) is None  # the estimate did not move
    assert board.heard[(255, 2)].updates == 3


def test_a_move_a_new_radius_and_another_channel_are_updates() -> None:
    board = EstimateBoard()
    board.on_statustext(255, LINE, 0.0)
    moved = board.on_statustext(255, "RSSI ch2 35.728157,-78.697304 r95 18m", 5.0)  # 0.00009 deg north: 10 m
    assert moved is not None and moved.moved_m == pytest.approx(10.0, abs=0.1)
    narrower = board.on_statustext(255, "RSSI ch2 35.728157,-78.697304 r95 12m", 10.0)
    assert narrower is not None and narrower.heard.radius95_m == 12.0
    other = board.on_marker(255, ICAO_BASE + 5, 357000000, -786000000, 11.0)  # a marker alone: no radius
    assert other is not None and other.heard.radius95_m is None and other.moved_m is None
    assert [r.split(":")[0] for r in board.rows(20.0)] == ["rssiloc ch2 sysid 255", "rssiloc ch5 sysid 255"]


def test_what_is_not_rssilocs_is_left_alone() -> None:
    board = EstimateBoard()
    assert board.on_statustext(1, "PreArm: Hardware safety switch", 0.0) is None
    assert board.on_marker(1, 0xA1B2C3, 357000000, -786000000, 0.0) is None  # a real aircraft
    assert board.on_marker(255, ICAO_BASE, 2_000_000_000, 0, 0.0) is None  # not a position
    assert board.heard == {} and board.rows(0.0) == ["rssiloc: no estimate heard yet"]


def test_map_objects_are_mavproxys_own() -> None:
    from MAVProxy.modules.mavproxy_map import mp_slipmap_util as slip

    from rssiloc.services.mavproxy.module import LAYER, map_objects

    label, circle = map_objects(Heard(255, 2, 35.728067, -78.697304, 18.0, 0.0))
    assert isinstance(label, slip.SlipLabel) and isinstance(circle, slip.SlipCircle)
    assert circle.key == "rssiloc:255:2:circle" and circle.layer == LAYER and circle.radius == 18.0
    assert circle.latlon == (35.728067, -78.697304) and label.label == "RSSI2 r95 18m"
    (only,) = map_objects(Heard(255, 2, 35.728067, -78.697304, None, 0.0))  # no radius: the label alone
    assert isinstance(only, slip.SlipLabel)

"""The explore-first strategy (services/planner/explore_first.py): the survey's coverage while an unfound channel's
posterior region is several places, the information planner once every one is a single place."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from rssiloc.services.planner import coverage, explore_first, strategies
from rssiloc.services.planner import strategy as info
from tests.support.planner_state import estimate, flown, position, state

pytestmark = pytest.mark.timeout(60)


def test_one_place_is_one_piece_holding_most_of_the_probability() -> None:
    est = estimate(50.0, 20.0, (400.0, 0.0, 400.0), 40.0)
    assert explore_first.one_place(est)  # no region (another method): as before
    assert explore_first.one_place(msgspec.structs.replace(est, region_pieces=1, region_top_mass=0.95))
    assert not explore_first.one_place(msgspec.structs.replace(est, region_pieces=2, region_top_mass=0.95))
    assert not explore_first.one_place(msgspec.structs.replace(est, region_pieces=1, region_top_mass=0.6))
    assert not explore_first.one_place(None)


def test_it_explores_while_several_places_fit_and_plans_on_information_after() -> None:
    est = estimate(50.0, 20.0, (400.0, 0.0, 400.0), 40.0)
    xy = np.column_stack((np.linspace(-300.0, 300.0, 80), np.full(80, -300.0)))  # a first lane flown
    several = flown(state({0: est}, position(0.0, -300.0)), xy, msgspec.structs.replace(
        est, region_pieces=3, region_top_mass=0.5, n_samples=200))
    d = explore_first.choose(several, 0)
    assert d.reason.startswith("exploring") and d.waypoints == coverage.choose(several, 0).waypoints
    one = flown(state({0: est}, position(0.0, -300.0)), xy, msgspec.structs.replace(
        est, region_pieces=1, region_top_mass=0.97, n_samples=200))
    assert explore_first.choose(one, 0) == info.choose(one, 0)
    assert "explore-first" in strategies.STRATEGY_TABLE

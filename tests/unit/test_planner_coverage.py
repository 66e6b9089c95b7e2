"""The coverage strategy (services/planner/coverage.py): the survey's passes in order, read back from the track;
local lanes about the estimate after; every waypoint inside the fence; stateless."""

from __future__ import annotations

import numpy as np
import pytest

from rssiloc.services.planner import coverage, strategies
from rssiloc.services.planner.search_state import SearchState
from tests.support.planner_state import box_fence, estimate, flown, local, position, state

pytestmark = pytest.mark.timeout(60)




def test_lanes_are_boustrophedon() -> None:
    got = coverage.lanes((0.0, 0.0, 100.0, 90.0), 30.0, 0.0, vertical=False)
    assert got == [(0.0, 0.0, 100.0, 0.0), (100.0, 30.0, 0.0, 30.0), (0.0, 60.0, 100.0, 60.0),
                   (100.0, 90.0, 0.0, 90.0)]


def test_progress_reads_the_ends_reached_in_order() -> None:
    ends = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 30.0]])
    past = np.array([[100.0, 0.0], [0.0, 0.0], [50.0, 0.0], [99.0, 1.0]])  # end 2 passed before end 1: not yet
    assert coverage.progress(ends, past, 0, 5.0) == (2, 4)
    assert coverage.progress(ends, past[:2], 0, 5.0)[0] == 1


def test_the_first_pass_starts_at_its_first_lane_then_follows_the_track() -> None:
    st = state({}, position(0.0, -380.0))
    d = coverage.choose(st, 0)
    first = local(d.waypoints[0].lat, d.waypoints[0].lon)
    ends = coverage.pass_points(st, coverage_box(st), coverage.PASS_SPACING_M, 0.0, vertical=False)
    assert np.allclose(first, ends[0], atol=0.5) and "pass 1" in d.reason
    # having flown the first lane, the next lane end is the target
    d2 = coverage.choose(flown(st, np.linspace(ends[0], ends[1], 40)), 0)
    assert np.allclose(local(d2.waypoints[0].lat, d2.waypoints[0].lon), ends[2], atol=0.5)
    assert coverage.choose(flown(st, np.linspace(ends[0], ends[1], 40)), 0) == d2  # stateless: same inputs, same


def coverage_box(st: SearchState) -> tuple[float, float, float, float]:
    ring = st.fence.rings_xy[0]
    m = coverage.INSET_M
    return (float(ring[:, 0].min()) + m, float(ring[:, 1].min()) + m, float(ring[:, 0].max()) - m,
            float(ring[:, 1].max()) - m)


def test_after_both_passes_it_flies_local_lanes_about_the_estimate_inside_the_fence() -> None:
    st = state({}, position(0.0, 0.0), fence=box_fence(200.0, 200.0))
    box = coverage_box(st)
    p1 = coverage.pass_points(st, box, coverage.PASS_SPACING_M, 0.0, vertical=False)
    p2 = coverage.pass_points(st, box, coverage.PASS_SPACING_M, 0.5 * coverage.PASS_SPACING_M, vertical=False)[::-1]
    path = np.vstack([np.linspace(a, b, 30) for a, b in zip(np.vstack([p1, p2])[:-1], np.vstack([p1, p2])[1:],
                                                                 strict=True)])
    est = estimate(120.0, 80.0, (100.0, 0.0, 100.0), 30.0)
    d = coverage.choose(flown(st, path, est), 0)
    assert "local lanes" in d.reason and d.channel == 0
    for wp in d.waypoints:
        x, y = local(wp.lat, wp.lon)
        assert abs(x - 120.0) <= 60.0 and abs(y - 80.0) <= 60.0  # inside the local square (3 x r95 = 90 m side)
        assert st.fence.contains_point(wp.lat, wp.lon, st.airframe.fence_margin_m)


def test_the_strategy_table() -> None:
    assert set(strategies.STRATEGY_TABLE) == {"info", "survey", "explore-first", "hill-climb"}
    assert strategies.make("survey") is coverage.choose
    with pytest.raises(ValueError, match="unknown strategy 'spiral'"):
        strategies.make("spiral")

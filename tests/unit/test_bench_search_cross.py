"""bench_search's lawnmower-cross reference: the scenario's own survey flown at right angles, the same box, lines
and spacing, so two equally good surveys of one world can be compared seed by seed."""

from __future__ import annotations

import numpy as np
import pytest

from bench.bench_search import crossed
from rssiloc.services.simulator import plan as P
from rssiloc.services.simulator.scenarios import build

pytestmark = pytest.mark.timeout(60)


def _xy(legs: tuple[P.Leg, ...]) -> np.ndarray:
    return np.array([(leg.x, leg.y) for leg in legs if isinstance(leg, P.Waypoint)])


def test_the_crossed_survey_covers_the_same_box_with_lines_the_other_way() -> None:
    sc = build("afar", 3)
    before, after = _xy(sc.plan.survey), _xy(crossed(sc).plan.survey)
    assert np.allclose(before.min(axis=0), after.min(axis=0)) and np.allclose(before.max(axis=0), after.max(axis=0))
    # each pass is a pair of waypoints: along y before, along x after, lines 30 m apart both times
    for xy, along, across in ((before, 1, 0), (after, 0, 1)):
        starts, ends = xy[0::2], xy[1::2]
        assert np.allclose(starts[:, across], ends[:, across])
        assert np.all(np.abs(ends[:, along] - starts[:, along]) > 200)
        assert np.allclose(np.diff(np.sort(starts[:, across])), 30.0)
    assert crossed(sc).links == sc.links and crossed(sc).plan.first_loiter == sc.plan.first_loiter


def test_a_survey_that_is_not_one_lawnmower_is_refused() -> None:
    sc = build("afar-hover", 0)  # the lawnmower, then a hover at its last point
    with pytest.raises(ValueError, match="not a plain lawnmower"):
        crossed(sc)

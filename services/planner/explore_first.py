"""The explore-first strategy (`rssiloc planner --strategy explore-first`): the survey's coverage while any unfound
channel's posterior region is more than one place, the information planner once every one is a single place.

Why (issue 23): the information planner measures what the next readings add about ml's point and a few others;
while the region has several pieces it spends the flight refining one of them and ties the lawnmower at 10 minutes,
while the survey's new ground at every range and bearing is what tells the pieces apart. The region is the
estimate's own (region_pieces, region_top_mass: services/estimator/ml/region.py). Stateless like both strategies it
delegates to (coverage.py reads its progress from the track), so a replay or a restarted planner flies alike.
"""

from __future__ import annotations

import dataclasses

from rssiloc.schemas.messages import Estimate
from rssiloc.services.planner import coverage
from rssiloc.services.planner import strategy as info
from rssiloc.services.planner.found import FOUND_TOP_MASS
from rssiloc.services.planner.search_state import Decision, SearchState


def one_place(est: Estimate | None) -> bool:
    """The estimate's region is a single place: one piece holding at least FOUND_TOP_MASS (an estimate without a
    region, from a method that has none, counts as one place)."""
    if est is None:
        return False
    if est.region_pieces is None or est.region_top_mass is None:
        return True
    return est.region_pieces == 1 and est.region_top_mass >= FOUND_TOP_MASS


def choose(state: SearchState, now_ns: int) -> Decision:
    """Explore (coverage.choose) while an unfound channel's region is several places, else info.choose."""
    unfound = [ch.estimate for c, ch in sorted(state.channels.items()) if c not in state.found]
    if unfound and not all(one_place(e) for e in unfound):
        d = coverage.choose(state, now_ns)
        return dataclasses.replace(d, reason=f"exploring (a region is several places): {d.reason}"[:256])
    return info.choose(state, now_ns)

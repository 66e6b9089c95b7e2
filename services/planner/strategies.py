"""The planner's strategies by name (`rssiloc planner --strategy NAME`; bench_search flies the same table).

Each entry makes a fresh `choose(state, now_ns) -> Decision` for one flight (a stateful baseline keeps its state in
the object it returns). Add a strategy: a module with its choose, and a row here.
"""

from __future__ import annotations

from collections.abc import Callable

from rssiloc.services.planner.search_state import Decision, SearchState

Choose = Callable[[SearchState, int], Decision]


def _info() -> Choose:
    from rssiloc.services.planner import strategy

    return strategy.choose


def _survey() -> Choose:
    from rssiloc.services.planner import coverage

    return coverage.choose


def _explore_first() -> Choose:
    from rssiloc.services.planner import explore_first

    return explore_first.choose


def _hill_climb() -> Choose:
    from rssiloc.services.planner.baselines import HillClimb

    return HillClimb().choose


# name -> (factory, one line for --help)
STRATEGY_TABLE: dict[str, tuple[Callable[[], Choose], str]] = {
    "info": (_info, "the information planner: where the next readings tell most (strategy.py)"),
    "survey": (_survey, "the survey's coverage coarse to fine, then new ground about the estimate (coverage.py)"),
    "explore-first": (_explore_first, "survey while an estimate's region is several places, info once it is one "
                                      "(explore_first.py)"),
    "hill-climb": (_hill_climb, "AERPAW's sample hill-climb, a baseline (baselines.py)"),
}
DEFAULT_STRATEGY = "info"


def make(name: str) -> Choose:
    """A fresh choose for strategy `name` (ValueError naming the choices for another)."""
    if name not in STRATEGY_TABLE:
        raise ValueError(f"unknown strategy {name!r}; choose from {', '.join(STRATEGY_TABLE)}")
    return STRATEGY_TABLE[name][0]()

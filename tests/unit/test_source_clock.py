"""The source clock (services/runtime/bus/source_clock.py): a lone wild timestamp is refused, a real jump followed."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from rssiloc.services.runtime.bus.source_clock import CONFIRM, JUMP_S, NS, SourceClock

T0 = 1_750_000_000 * NS
YEAR = 365 * 86_400 * NS


def test_a_lone_message_a_year_ahead_is_refused_and_time_goes_on() -> None:
    c = SourceClock()
    assert c.admit(T0) and c.admit(T0 + NS)
    assert not c.admit(T0 + YEAR)
    assert c.now_ns == T0 + NS and c.refused == 1
    assert c.admit(T0 + 2 * NS) and c.now_ns == T0 + 2 * NS  # the genuine stream goes on, at once


def test_a_real_jump_is_followed_after_confirm_agreeing_messages() -> None:
    c = SourceClock()
    c.admit(T0)
    later = T0 + 3600 * NS  # a replay of a flight an hour later
    got = [c.admit(later + k * NS) for k in range(CONFIRM)]
    assert got == [False] * (CONFIRM - 1) + [True] and c.now_ns == later + (CONFIRM - 1) * NS
    assert c.admit(later + CONFIRM * NS)


def test_three_forged_times_among_genuine_ones_never_move_it() -> None:
    c = SourceClock()
    c.admit(T0)
    for k in range(1, 30):  # a forger's SYSTEM_TIME every other message, the genuine stream between
        assert not c.admit(T0 + YEAR + k * NS)
        assert c.admit(T0 + k * NS)
    assert c.now_ns == T0 + 29 * NS


def test_the_past_is_admitted_and_never_moves_it_back() -> None:
    c = SourceClock()
    c.admit(T0)
    assert c.admit(T0 - YEAR) and c.now_ns == T0


@given(st.lists(st.integers(min_value=0, max_value=int(JUMP_S) * NS), min_size=1, max_size=200))
def test_a_stream_without_jumps_is_admitted_whole_and_the_clock_is_its_maximum(steps: list[int]) -> None:
    c = SourceClock()
    t, seen = T0, []
    for s in steps:
        t += s
        assert c.admit(t)
        seen.append(t)
    assert c.now_ns == max(seen) and c.refused == 0


def test_a_burst_at_one_instant_never_confirms_a_jump() -> None:
    """Three (or thirty) forged messages of one wild time in a row: no span of time, no jump."""
    c = SourceClock()
    c.admit(T0)
    assert not any(c.admit(T0 + YEAR) for _ in range(30))
    assert c.now_ns == T0

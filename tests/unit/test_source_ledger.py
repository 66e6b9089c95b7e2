"""The ledger behind a history subscription (services/runtime/bus/source_ledger.py): one owner per publisher, each
sample handed on once, in rising sequence order."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from rssiloc.services.runtime.bus.source_ledger import SourceLedger, source_of_token

S = ("7f4058c1d39b998c75cd3aaf60a9a0c3", 6)


def test_the_next_in_sequence_passes_whoever_brings_it_and_others_wait_their_turn() -> None:
    ledger = SourceLedger()
    assert ledger.admit("*", S, 0, 0) == []  # nobody claimed the publisher: nothing is known of it
    assert ledger.claim_if_empty(S, "k#1")
    assert ledger.admit("*", S, 0, 0) == [0]  # a publisher's first sample: nothing can come before it
    assert ledger.admit("*", S, 2, 2) == []  # out of turn, from another than the owner: held
    assert ledger.admit("k#1", S, 1, 1) == [1, 2]  # its turn came
    assert ledger.admit("*", S, 1, 1) == [] and ledger.admit("k#1", S, 2, 2) == []  # each once
    assert ledger.owner(S) == "k#1" and ledger.delivered(S) == 2 and ledger.owners() == {"k#1"}


def test_the_owners_gaps_pass_as_its_recovery_decided_them() -> None:
    ledger = SourceLedger()
    ledger.claim_if_empty(S, "k#1")
    assert ledger.admit("k#1", S, 0, 0) == [0]
    assert ledger.admit("k#1", S, 5, 5) == [5]  # zenoh-ext reported 1..4 missed
    assert ledger.admit("*", S, 9, 9) == []  # another's out of turn waits
    assert ledger.admit("k#1", S, 8, 8) == [8, 9]


def test_the_owners_first_sample_brings_the_held_older_ones_first() -> None:
    ledger = SourceLedger()
    ledger.claim_if_empty(S, "k")
    assert ledger.admit("*", S, 2, "two") == [] and ledger.admit("*", S, 3, "three") == []
    # the owner's history starts at sn 5 (a shallow cache): what the expression saw of it goes first
    assert ledger.admit("k", S, 5, "five") == ["two", "three", "five"]
    assert ledger.admit("*", S, 4, "four") == []


def test_a_claim_takes_a_publisher_only_while_nothing_of_it_was_handed_on() -> None:
    ledger = SourceLedger()
    assert ledger.claim_if_empty(S, "k#1")
    assert ledger.admit("*", S, 105, 105) == []  # a live sample ahead of the history the claim awaits: held
    assert ledger.claim_if_empty(S, "k#2")  # claimed again (a second appearance): still nothing handed on
    assert ledger.admit("k#1", S, 0, 0) == [0]  # the next in sequence, even from the old owner
    assert not ledger.claim_if_empty(S, "k#3")
    assert ledger.owner(S) == "k#2"


def test_an_owner_whose_first_sample_is_newer_than_its_cache_held_lost_the_history() -> None:
    ledger = SourceLedger()
    ledger.claim_if_empty(S, "k#1")
    ledger.cached(S, "k#1", 104)  # the probe: the cache's newest was sn 104 before k#1 was declared
    assert ledger.admit("k#1", S, 105, 105) is None  # k#1 starts after it: 0..104 did not come first
    assert ledger.claim_if_empty(S, "k#2")  # a new owner; what arrived meanwhile stays held
    ledger.cached(S, "k#2", 106)
    assert ledger.admit("k#2", S, 0, 0) == [0]
    assert ledger.admit("k#2", S, 104, 104) == [104, 105]  # (its recovery's gap), then the held one at its turn
    assert ledger.admit("k#2", S, 106, 106) == [106]
    assert ledger.admit("k#1", S, 108, 108) == []  # the old owner, out of turn


def test_an_owner_that_brought_copies_first_passes_its_later_gaps() -> None:
    ledger = SourceLedger()
    ledger.claim_if_empty(S, "k")
    ledger.cached(S, "k", 0)
    assert [ledger.admit("*", S, sn, sn) for sn in range(3)] == [[0], [1], [2]]  # the expression's, in turn
    assert [ledger.admit("k", S, sn, sn) for sn in range(3)] == [[], [], []]  # the owner's copies
    assert ledger.admit("k", S, 10, 10) == [10]  # after an outage: what its recovery could not get is a gap


def test_a_lost_history_after_some_was_handed_on_wants_a_new_owner_too() -> None:
    ledger = SourceLedger()
    ledger.claim_if_empty(S, "k#1")
    ledger.cached(S, "k#1", 50)
    assert ledger.admit("*", S, 0, 0) == [0]
    assert ledger.admit("k#1", S, 105, 105) is None  # its first sample, past the cache's newest: history lost
    assert not ledger.claim_if_empty(S, "k#2") and ledger.claim(S, "k#2", only_if_empty=False)
    assert ledger.admit("k#2", S, 0, 0) == [] and ledger.admit("k#2", S, 1, 1) == [1]
    assert ledger.take_unreported(S) == 0


def test_a_new_owners_history_past_what_was_handed_on_is_a_counted_miss() -> None:
    ledger = SourceLedger()
    ledger.claim_if_empty(S, "k#1")
    assert [ledger.admit("*", S, sn, sn) for sn in range(3)] == [[0], [1], [2]]
    ledger.claim(S, "k#2", only_if_empty=False)
    assert ledger.admit("*", S, 11, 11) == []  # held
    assert ledger.admit("k#2", S, 9, 9) == [9]  # its cache (depth 2) starts at 9: 3..8 are gone
    assert ledger.take_unreported(S) == 6 and ledger.take_unreported(S) == 0
    assert ledger.admit("k#2", S, 10, 10) == [10, 11]


def test_at_most_max_held_are_kept_the_newest() -> None:
    ledger = SourceLedger(max_held=3)
    ledger.claim_if_empty(S, "k")
    for sn in range(1, 7):
        ledger.admit("*", S, sn, sn)
    assert ledger.admit("k", S, 9, 9) == [4, 5, 6, 9]


def test_publishers_are_independent() -> None:
    ledger = SourceLedger()
    other = (S[0], 7)
    ledger.claim_if_empty(S, "")
    ledger.claim_if_empty(other, "")
    assert ledger.admit("", S, 9, 9)  # the owner's first (no cache probed)
    assert ledger.admit("", other, 0, 0)
    assert ledger.delivered(S) == 9 and ledger.delivered(other) == 0
    assert ledger.delivered(("00", 1)) is None and ledger.owner(("00", 1)) is None


def test_a_token_names_its_key_and_publisher() -> None:
    assert source_of_token(f"rssiloc/v1/rssi/0/@adv/pub/{S[0]}/6/_") == ("rssiloc/v1/rssi/0", S)
    assert source_of_token(f"rssiloc/v1/rssi/0/@adv/pub/{S[0]}/6/meta/more") == ("rssiloc/v1/rssi/0", S)
    for other in (f"rssiloc/v1/rssi/0/@adv/pub/{S[0]}/uhlc/_",  # a timestamped publisher: no entity id
                  f"rssiloc/v1/rssi/0/@adv/sub/{S[0]}/6/_", "rssiloc/v1/rssi/0", f"x/@adv/pub/{S[0]}"):
        assert source_of_token(other) is None


@given(st.lists(st.tuples(st.sampled_from(["k", "*"]), st.integers(0, 40)), max_size=200))
def test_what_passes_is_a_rising_sequence_each_once(arrivals: list[tuple[str, int]]) -> None:
    ledger = SourceLedger()
    ledger.claim_if_empty(S, "k")
    passed = [sn for by, sn in arrivals for sn in ledger.admit(by, S, sn, sn) or []]
    assert passed == sorted(set(passed))
    assert set(passed) <= {sn for _by, sn in arrivals}


@given(st.lists(st.integers(0, 40), max_size=200))
def test_without_the_owner_what_passes_is_the_run_from_the_first_sample(arrivals: list[int]) -> None:
    ledger = SourceLedger()
    ledger.claim_if_empty(S, "k")
    passed = [sn for a in arrivals for sn in ledger.admit("*", S, a, a) or []]
    run = 0
    while run in set(arrivals):
        run += 1
    assert passed == list(range(run))

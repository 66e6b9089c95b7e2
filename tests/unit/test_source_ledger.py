"""The ledger behind a history subscription (services/runtime/bus/source_ledger.py): one owner per publisher, each
sample handed on once, in rising sequence order."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from rssiloc.services.runtime.bus.source_ledger import SourceLedger, source_of_token

S = ("7f4058c1d39b998c75cd3aaf60a9a0c3", 6)


def test_only_the_claimant_hands_a_publisher_on() -> None:
    ledger = SourceLedger()
    assert ledger.admit("", S, 5, "a") == []  # nobody claimed it: its history is not yet known to come first
    assert ledger.claim_if_empty(S, "k#1")
    assert ledger.admit("k#2", S, 6, "b") == []  # another subscriber's copy of the same publisher
    assert ledger.admit("k#1", S, 6, "b") == ["b"]
    assert ledger.owner(S) == "k#1" and ledger.delivered(S) == 6 and ledger.owners() == {"k#1"}


def test_a_sample_passes_once_and_never_after_a_newer_one() -> None:
    ledger = SourceLedger()
    ledger.claim_if_empty(S, "")
    assert [bool(ledger.admit("", S, sn, sn)) for sn in (0, 1, 1, 0, 3, 2, 4)] == [True, True, False, False, True,
                                                                                    False, True]


def test_a_claim_takes_a_publisher_only_while_nothing_of_it_was_handed_on() -> None:
    ledger = SourceLedger()
    assert ledger.claim_if_empty(S, "rssiloc/v1/rssi/0")
    assert ledger.admit("", S, 105, 105) == []  # the expression's live sample, ahead of the history the claim awaits
    assert ledger.claim_if_empty(S, "rssiloc/v1/rssi/0")  # claimed again (a second appearance): still nothing handed on
    assert ledger.admit("rssiloc/v1/rssi/0", S, 0, 0) == [0]
    assert not ledger.claim_if_empty(S, "")
    assert ledger.owner(S) == "rssiloc/v1/rssi/0"


def test_what_was_held_goes_first_when_older_than_the_owners_first_sample() -> None:
    ledger = SourceLedger()
    assert not ledger.hold(S, 0, "svd")  # nobody claimed the publisher: nothing is waited for
    assert ledger.claim_if_empty(S, "k")
    assert ledger.hold(S, 0, "svd") and ledger.hold(S, 1, "paper") and ledger.hold(S, 2, "later")
    # the key's cache (depth 1) holds only sn 1: the held sn 0 goes first; sn 2 will come from the key's own stream
    assert ledger.admit("k", S, 1, "paper") == ["svd", "paper"]
    assert ledger.admit("k", S, 2, "later") == ["later"]
    assert not ledger.hold(S, 3, "x")  # once the owner hands on, nothing is held


def test_an_owner_whose_first_sample_is_newer_than_its_cache_held_lost_the_history() -> None:
    ledger = SourceLedger()
    ledger.claim_if_empty(S, "k#1")
    ledger.cached(S, "k#1", 104)  # the probe: the cache's newest was sn 104 before k#1 was declared
    assert ledger.admit("k#1", S, 105, 105) is None  # k#1 starts after it: 0..104 did not come first
    assert ledger.claim_if_empty(S, "k#2")  # a new owner; what arrived meanwhile stays held
    ledger.cached(S, "k#2", 106)
    assert ledger.admit("k#2", S, 0, 0) == [0]  # the history from its start, then on in order
    assert ledger.admit("k#2", S, 1, 1) == [1]
    assert ledger.admit("k#1", S, 2, 2) == []


def test_at_most_max_held_are_kept_the_newest() -> None:
    ledger = SourceLedger(max_held=3)
    ledger.claim_if_empty(S, "k")
    for sn in range(6):
        ledger.hold(S, sn, sn)
    assert ledger.admit("k", S, 9, 9) == [3, 4, 5, 9]


def test_publishers_are_independent() -> None:
    ledger = SourceLedger()
    other = (S[0], 7)
    ledger.claim_if_empty(S, "")
    ledger.claim_if_empty(other, "")
    assert ledger.admit("", S, 9, 9)
    assert ledger.admit("", other, 0, 0)
    assert ledger.delivered(S) == 9 and ledger.delivered(other) == 0
    assert ledger.delivered(("00", 1)) is None and ledger.owner(("00", 1)) is None


def test_a_token_names_its_key_and_publisher() -> None:
    assert source_of_token(f"rssiloc/v1/rssi/0/@adv/pub/{S[0]}/6/_") == ("rssiloc/v1/rssi/0", S)
    assert source_of_token(f"rssiloc/v1/rssi/0/@adv/pub/{S[0]}/6/meta/more") == ("rssiloc/v1/rssi/0", S)
    for other in (f"rssiloc/v1/rssi/0/@adv/pub/{S[0]}/uhlc/_",  # a timestamped publisher: no entity id
                  f"rssiloc/v1/rssi/0/@adv/sub/{S[0]}/6/_", "rssiloc/v1/rssi/0", f"x/@adv/pub/{S[0]}"):
        assert source_of_token(other) is None


@given(st.lists(st.tuples(st.sampled_from(["k#1", "k#2"]), st.integers(0, 40)), max_size=200))
def test_what_passes_is_the_claimants_rising_sequence(arrivals: list[tuple[str, int]]) -> None:
    ledger = SourceLedger()
    ledger.claim_if_empty(S, "k#1")
    passed = [(owner, sn) for owner, sn in arrivals if ledger.admit(owner, S, sn, sn)]  # no probe: no None
    assert {owner for owner, _ in passed} <= {"k#1"}
    sns = [sn for _, sn in passed]
    assert sns == sorted(set(sns))
    own = [sn for owner, sn in arrivals if owner == "k#1"]
    assert sns[-1:] == [max(own)] if own else sns == []  # the claimant's newest is the last handed on

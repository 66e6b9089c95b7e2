"""Fuzz of every bus decoder: for each message class of schemas.messages.MESSAGES, decode() of
random JSON values, random bytes and mutations of valid encoded messages raises MessageError and nothing else, and a
valid message round-trips; Bus's subscriber callback (Bus._decoder) never raises and either delivers a valid
message on a key that agrees with it or counts exactly one rejection.

Valid messages come from tests/support/message_strategies.py, built from the msgspec Structs themselves, so a new
field or message is fuzzed without touching this file.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import string
from collections.abc import Callable
from typing import Any

import msgspec
import msgspec.inspect as mi
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rssiloc.schemas import keys
from rssiloc.schemas.messages import MESSAGES, RssiSample
from rssiloc.schemas.validation import MAX_PAYLOAD_BYTES, MessageError, decode, encode
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from tests.support.message_strategies import field_values, json_values, message, split_optional, struct_fields

EXAMPLES = 300  # per test and message class; `pytest -q` reports each test's run, --hypothesis-show-statistics more
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
IDS = [cls.__name__ for cls in MESSAGES]

def key_for(msg: Any) -> str:
    """The registry key a valid `msg` is published on (its ids filled in from the message)."""
    spec = next(s for s in keys.REGISTRY if s.message is type(msg))
    names = [n for _lit, n, _f, _c in string.Formatter().parse(spec.template) if n]
    return spec.template.format(**{n: getattr(msg, n) for n in names})


def decode_or_reject(cls: type, payload: bytes) -> Any:
    """decode(); MessageError is the only failure allowed (anything else fails the test with its traceback)."""
    try:
        return decode(cls, payload)
    except MessageError:
        return None


# -- schemas.validation.decode ----------------------------------------------------------------------------------
@pytest.mark.parametrize("cls", MESSAGES, ids=IDS)
@FUZZ
@given(data=st.data())
def test_valid_message_round_trips(cls: type, data: st.DataObject) -> None:
    msg = data.draw(message(cls))
    payload = encode(msg)
    assert len(payload) <= MAX_PAYLOAD_BYTES
    assert decode(cls, payload) == msg
    assert encode(decode(cls, payload)) == payload


@pytest.mark.parametrize("cls", MESSAGES, ids=IDS)
@FUZZ
@given(value=json_values)
def test_random_json_value_raises_only_message_error(cls: type, value: Any) -> None:
    decode_or_reject(cls, json.dumps(value).encode())  # json.dumps writes NaN/Infinity: those must be refused too


@pytest.mark.parametrize("cls", MESSAGES, ids=IDS)
@FUZZ
@given(data=st.data())
def test_right_field_names_with_random_values_raise_only_message_error(cls: type, data: st.DataObject) -> None:
    """Objects with the message's own field names (the path past the field checks) and random values."""
    names = [f.name for f in msgspec.structs.fields(cls)]
    obj = data.draw(st.dictionaries(st.sampled_from(names), field_values, min_size=1))
    got = decode_or_reject(cls, json.dumps(obj).encode())
    if got is not None:
        assert isinstance(got, cls)
        encode(got)  # what was accepted is a message its own sender could send


@pytest.mark.parametrize("cls", MESSAGES, ids=IDS)
@FUZZ
@given(payload=st.binary(max_size=2048))
def test_random_bytes_raise_only_message_error(cls: type, payload: bytes) -> None:
    decode_or_reject(cls, payload)


def mutate(payload: bytes, data: st.DataObject) -> bytes:
    """One to four byte-level edits of a valid payload: flip, insert, delete, truncate, duplicate a span."""
    out = bytearray(payload)
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, max(len(out) - 1, 0)))
        op = data.draw(st.sampled_from(["flip", "set", "insert", "delete", "truncate", "duplicate"]))
        if op == "flip" and out:
            out[i] ^= 1 << data.draw(st.integers(0, 7))
        elif op == "set" and out:
            out[i] = data.draw(st.sampled_from(b'{}[]",:0123456789.-eE ntfu\\\x00\xff'))
        elif op == "insert":
            out[i:i] = data.draw(st.binary(min_size=1, max_size=16) | st.sampled_from(
                [b"[" * 64, b'{"a":' * 16, b"1e999", b"NaN", b"-Infinity", b"\\ud800", b"\xc3\x28"]))
        elif op == "delete" and out:
            del out[i:i + data.draw(st.integers(1, 16))]
        elif op == "truncate":
            del out[i:]
        elif op == "duplicate" and out:
            out[i:i] = out[i:i + data.draw(st.integers(1, 64))]
    return bytes(out)


@pytest.mark.parametrize("cls", MESSAGES, ids=IDS)
@FUZZ
@given(data=st.data())
def test_mutated_valid_message_raises_only_message_error(cls: type, data: st.DataObject) -> None:
    payload = mutate(encode(data.draw(message(cls))), data)
    got = decode_or_reject(cls, payload)
    if got is not None:  # a mutation can leave a valid message (a digit changed within bounds)
        assert isinstance(got, cls)
        assert decode(cls, encode(got)) == got


@pytest.mark.parametrize("cls", MESSAGES, ids=IDS)
@FUZZ
@given(data=st.data())
def test_field_replaced_dropped_or_added_raises_only_message_error(cls: type, data: st.DataObject) -> None:
    """JSON-level mutations of a valid message: one field's value replaced by any JSON value, a field removed, or an
    unknown one added."""
    obj = json.loads(encode(data.draw(message(cls))))
    name = data.draw(st.sampled_from(sorted(obj)))
    op = data.draw(st.sampled_from(["replace", "drop", "add"]))
    if op == "replace":
        obj[name] = data.draw(field_values)
    elif op == "drop":
        del obj[name]
    else:
        obj[data.draw(st.text(min_size=1, max_size=12).filter(lambda k: k not in obj))] = data.draw(json_values)
    got = decode_or_reject(cls, json.dumps(obj).encode())
    if op == "add":
        assert got is None, "an unknown field was accepted"
    if got is not None:
        assert decode(cls, encode(got)) == got


# -- services.runtime.bus.zenoh_bus.Bus's subscriber callback ---------------------------------------------------
@dataclasses.dataclass
class FakePayload:
    data: bytes

    def to_bytes(self) -> bytes:
        return self.data


@dataclasses.dataclass
class FakeSample:
    """What Bus._decoder reads of a zenoh.Sample: its key expression and payload."""

    key_expr: str
    payload: FakePayload


def bus_callback(cls: type) -> tuple[Any, Counters, list[tuple[str, Any]]]:
    counters = Counters(logging.getLogger("test.fuzz.bus"))
    delivered: list[tuple[str, Any]] = []
    bus = Bus(None, counters)  # type: ignore[arg-type]  # the decoder path never touches the session
    return bus._decoder(cls, lambda k, m: delivered.append((k, m))), counters, delivered


@functools.cache  # one strategy per class, not one per example: building it cost more than drawing from it
def payloads(cls: type) -> st.SearchStrategy[tuple[str, bytes]]:
    """(key, payload): valid on their own key, valid on another message's key, mutated, random JSON, random bytes."""
    valid = message(cls).map(lambda m: (key_for(m), encode(m)))
    other_key = st.tuples(st.sampled_from(MESSAGES).flatmap(message).map(key_for), message(cls).map(encode))
    junk_key = st.sampled_from(["rssiloc/v1/rssi/0", "rssiloc/x/estimate/300/gcs", "rssiloc/alive/a/b", "x"])
    return st.one_of(valid, other_key,
                     st.tuples(junk_key, json_values.map(lambda v: json.dumps(v).encode())),
                     st.tuples(junk_key, st.binary(max_size=1024)))


@pytest.mark.parametrize("cls", MESSAGES, ids=IDS)
@FUZZ
@given(data=st.data())
def test_bus_callback_never_raises_and_counts_each_rejection(cls: type, data: st.DataObject) -> None:
    key, payload = data.draw(payloads(cls))
    if data.draw(st.booleans()):
        payload = mutate(payload, data)
    on_sample, counters, delivered = bus_callback(cls)
    on_sample(FakeSample(key, FakePayload(payload)))  # must not raise, whatever arrives
    rejected = counters.rejected_total()
    assert len(delivered) + rejected == 1, (delivered, counters.snapshot())
    assert counters["handler_errors"] == 0
    if delivered:
        got_key, msg = delivered[0]
        assert got_key == key and isinstance(msg, cls)
        assert decode(cls, encode(msg)) == msg
    else:
        assert set(counters.snapshot()) <= {"rejected_bad_message", "rejected_key_mismatch"}, counters.snapshot()


@pytest.mark.parametrize("cls", MESSAGES, ids=IDS)
@FUZZ
@given(data=st.data())
def test_bus_callback_delivers_every_valid_message_on_its_own_key(cls: type, data: st.DataObject) -> None:
    msg = data.draw(message(cls))
    on_sample, counters, delivered = bus_callback(cls)
    on_sample(FakeSample(key_for(msg), FakePayload(encode(msg))))
    assert delivered == [(key_for(msg), msg)], counters.snapshot()
    assert counters.rejected_total() == 0


def test_a_handler_that_raises_is_counted_not_raised() -> None:
    counters = Counters(logging.getLogger("test.fuzz.bus"))

    def broken(_key: str, _msg: Any) -> None:
        raise RuntimeError("handler bug")

    # Any: a FakeSample stands in for the zenoh.Sample the callback takes; no session: the decoder never uses it
    on_sample: Callable[[Any], None] = Bus(None, counters)._decoder(RssiSample, broken)  # type: ignore[arg-type]
    msg = RssiSample(t_ns=1, vehicle="v1", channel=0, lat=0.0, lon=0.0, alt_m=0.0, rel_alt_m=0.0, rssi_dbm=-50.0)
    on_sample(FakeSample(key_for(msg), FakePayload(encode(msg))))
    assert counters["handler_errors"] == 1
    assert counters.rejected_total() == 0


@pytest.mark.parametrize("cls", MESSAGES, ids=IDS)
@settings(max_examples=10, deadline=None)
@given(data=st.data())
def test_a_huge_integer_in_any_number_field_is_a_message_error(cls: type, data: st.DataObject) -> None:
    """Regression (found by this fuzz): an integer beyond float range in a float field raised OverflowError."""
    obj = json.loads(encode(data.draw(message(cls))))
    numeric = [f.name for f in struct_fields(cls) if isinstance(split_optional(f.type)[0], mi.IntType | mi.FloatType)]
    assert numeric
    for name in numeric:
        for big in (10**309, -(10**400)):
            with pytest.raises(MessageError):
                decode(cls, json.dumps({**obj, name: big}))

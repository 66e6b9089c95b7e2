"""Hypothesis strategies for the bus's messages: valid messages built from the msgspec Structs themselves
(msgspec.inspect: each field's type, its Meta bounds and pattern, which also drive the JSON Schemas), so a new field
or message is covered without touching the tests; JSON values and numbers at the parsers' edges for the fuzzers."""

from __future__ import annotations

import functools
import re
from typing import Any

import msgspec.inspect as mi
from hypothesis import strategies as st

from rssiloc.schemas.validation import INT64_MAX, INT64_MIN

# numbers where parsers and converters have edges: int64 and uint64 limits, beyond float range, -0.0, subnormals
EDGE_NUMBERS = st.sampled_from([0, -1, 2**53 + 1, INT64_MAX, INT64_MAX + 1, INT64_MIN, INT64_MIN - 1, 2**64, -(2**64),
                                10**308, 10**309, -(10**309), 10**400, 0.0, -0.0, 5e-324, 1.7976931348623157e308,
                                1e-300, 90.0000000001, -90.0000000001, 180.0, 360.0001])
json_scalars = st.one_of(st.none(), st.booleans(), st.integers(), EDGE_NUMBERS,
                         st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=80))
json_values = st.recursive(json_scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=6), st.dictionaries(st.text(max_size=12), inner, max_size=6)), max_leaves=40)
# a field's replacement: the edges often, so that each field meets each edge within a few hundred examples
field_values = st.one_of(EDGE_NUMBERS, json_scalars, json_values)


# -- valid messages from the Structs ----------------------------------------------------------------------------
def _unwrap(t: mi.Type) -> mi.Type:
    return _unwrap(t.type) if isinstance(t, mi.Metadata) else t


def split_optional(t: mi.Type) -> tuple[mi.Type, bool]:
    t = _unwrap(t)
    if isinstance(t, mi.UnionType):
        args = [_unwrap(a) for a in t.types if not isinstance(a, mi.NoneType)]
        return args[0], True
    return t, False


def _value(t: mi.Type) -> st.SearchStrategy[Any]:
    inner, nullable = split_optional(t)
    base: st.SearchStrategy[Any]
    if isinstance(inner, mi.BoolType):
        base = st.booleans()
    elif isinstance(inner, mi.IntType):
        base = st.integers(INT64_MIN if inner.ge is None else inner.ge, INT64_MAX if inner.le is None else inner.le)
    elif isinstance(inner, mi.FloatType):
        base = st.floats(inner.ge, inner.le, allow_nan=False, allow_infinity=False)
    elif isinstance(inner, mi.StrType):
        pattern = inner.pattern  # \A..\Z (exact): what fullmatch asks for
        base = (st.from_regex(re.compile(pattern.removeprefix("\\A").removesuffix("\\Z")), fullmatch=True)
                if pattern else st.text(max_size=min(40, inner.max_length or 40)))
    elif isinstance(inner, mi.StructType):
        base = message(inner.cls)
    elif isinstance(inner, mi.VarTupleType):
        base = st.lists(_value(inner.item_type), max_size=4).map(tuple)
    elif isinstance(inner, mi.DictType):
        base = st.dictionaries(st.text(max_size=30), _value(inner.value_type), max_size=8)
    else:
        raise TypeError(f"no strategy for {inner!r}: extend tests/support/message_strategies.py")
    return st.one_of(st.none(), base) if nullable else base


@functools.cache
def struct_fields(cls: type) -> tuple[mi.Field, ...]:
    info = mi.type_info(cls)
    assert isinstance(info, mi.StructType)
    return info.fields


# built once per class: strategies are immutable and reusable, and building one (msgspec.inspect, typing's
# annotation evaluation, st.builds' validation) cost more than drawing from it, the fuzzers building one per example
@functools.cache
def message(cls: type) -> st.SearchStrategy[Any]:
    return st.builds(cls, **{f.name: _value(f.type) for f in struct_fields(cls)})

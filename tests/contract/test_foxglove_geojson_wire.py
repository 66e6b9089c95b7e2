"""The report's reader of foxglove.GeoJSON payloads (runtime/foxglove/geojson_wire.py) against the protobuf package's
parser of the schema foxglove-sdk publishes, on payloads the sdk wrote and on arbitrary bytes."""

from __future__ import annotations

import pytest
from foxglove.messages import GeoJson
from google.protobuf.message import DecodeError
from hypothesis import given, settings
from hypothesis import strategies as st

from rssiloc.services.runtime.foxglove.geojson_wire import geojson_text
from tests.contract.test_foxglove_map import GEOJSON_CLASS as GEOJSON  # the sdk schema's protobuf class


@settings(max_examples=300, deadline=None)
@given(text=st.text(st.characters(exclude_categories=["Cs"]), max_size=2000))
def test_the_text_of_what_the_sdk_writes_is_what_protobuf_reads(text: str) -> None:
    payload = GeoJson(geojson=text).encode()
    assert geojson_text(payload) == GEOJSON.FromString(payload).geojson == text


@settings(max_examples=500, deadline=None)
@given(data=st.binary(max_size=200))
def test_arbitrary_bytes_give_protobufs_answer_or_a_value_error(data: bytes) -> None:
    try:
        want = GEOJSON.FromString(data).geojson
    except DecodeError:
        with pytest.raises(ValueError):
            geojson_text(data)
        return
    try:
        got = geojson_text(data)
    except ValueError:
        return  # stricter than protobuf (e.g. a group wire type protobuf skips): a clear error, never a wrong text
    assert got == want


def test_unknown_fields_are_skipped_and_the_last_geojson_wins() -> None:
    first, second = GeoJson(geojson="a").encode(), GeoJson(geojson="bc").encode()
    varint_field, fixed64_field = b"\x10\x96\x01", b"\x19" + bytes(8)  # field 2 varint 150, field 3 fixed64
    assert geojson_text(varint_field + first + fixed64_field + second) == "bc"
    assert geojson_text(b"") == ""


def test_a_field_number_beyond_protobufs_limit_is_an_error() -> None:
    with pytest.raises(ValueError, match="field number"):  # hypothesis found it: protobuf refuses this key
        geojson_text(b"\xa5\x80\x80\x80\x10\x00\x00\x00\x00")

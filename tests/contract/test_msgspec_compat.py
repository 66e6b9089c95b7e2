"""The msgspec codec reads what the dataclass codec before it wrote, and writes the same bytes (issue 13, item 3).

Reference data, written by the old codec (json.dumps over the dataclasses) before the switch: `tests/data/
old_codec_demo.mcap` (a whole `rssiloc demo` recording) and `tests/data/old_codec_payloads.tsv` (edge cases of every
field: exponent floats, -0.0, subnormals, non-ASCII, ints in float fields). The old encoder was, exactly,
`json.dumps(<the message as plain values>, allow_nan=False, separators=(",", ":"))`: the property tests below use
that as the reference for any valid message.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from rssiloc.schemas import validation
from rssiloc.schemas.messages import (
    BY_NAME,
    MESSAGES,
    Estimate,
    RssiSample,
    ServiceStatus,
    SimTruth,
    TransmitterTruth,
)
from rssiloc.schemas.validation import MessageError, decode, encode
from tests.support.message_strategies import message as valid_message

DATA = Path(__file__).resolve().parents[1] / "data"
IDS = [c.__name__ for c in MESSAGES]
EXAMPLES = 200  # per class
PROPS = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))


def old_encoder(msg: Any) -> bytes:
    """The encoder before msgspec, for a valid message (rssiloc.schemas.validation.encode at commit 5663662); a
    message whose later fields (ADDED_FIELDS) are all null is the message of before they existed."""
    d = msgspec.to_builtins(msg)
    added = getattr(type(msg), "ADDED_FIELDS", ())
    if all(d[f] is None for f in added):
        d = {k: v for k, v in d.items() if k not in added}
    return json.dumps(d, allow_nan=False, separators=(",", ":")).encode()


# -- recorded data ----------------------------------------------------------------------------------------------
def test_a_recording_made_by_the_old_codec_decodes_and_re_encodes_to_the_recorded_bytes() -> None:
    seen: dict[str, int] = {}
    with (DATA / "old_codec_demo.mcap").open("rb") as f:
        for schema, channel, m in make_reader(f).iter_messages():
            assert schema is not None and schema.name in BY_NAME, channel.topic
            msg = decode(BY_NAME[schema.name], m.data)
            assert encode(msg) == m.data, (channel.topic, m.data)
            seen[schema.name] = seen.get(schema.name, 0) + 1
    assert seen == {"VehiclePosition": 2794, "RssiSample": 1116, "ServiceStatus": 41, "Estimate": 40,
                    "Calibration": 2, "SimTruth": 1}


def corpus() -> list[tuple[str, bytes, bytes]]:
    rows = []
    for line in (DATA / "old_codec_payloads.tsv").read_text().splitlines():
        name, payload, canonical = line.split("\t")
        rows.append((name, payload.encode(), canonical.encode()))
    return rows


def test_old_payloads_decode_to_the_same_values_and_re_encode_as_the_old_codec_did() -> None:
    """Column 3 is what the old codec's decode+encode made of column 2 (the same bytes, except an int literal in a
    float field, read as a float: 16 -> 16.0, as both codecs do)."""
    rows = corpus()
    # the corpus predates the guidance messages: it covers every message the old codec had
    old_messages = {"RssiSample", "VehiclePosition", "Calibration", "Estimate", "ServiceStatus", "SimTruth"}
    assert len(rows) > 150 and {name for name, _p, _c in rows} == old_messages <= set(BY_NAME)
    tricky = 0
    for name, payload, canonical in rows:
        cls = BY_NAME[name]
        msg = decode(cls, payload)
        assert encode(msg) == canonical, payload
        assert encode(decode(cls, canonical)) == canonical
        assert decode(cls, canonical) == msg
        tricky += b"e-" in canonical or b"e+" in canonical or b"\\u" in canonical
    assert tricky > 50  # the corpus does exercise msgspec's other notations (PY_COMPAT's slow path)


# -- the same bytes for any valid message -----------------------------------------------------------------------
EDGE_FLOATS = [0.0, -0.0, 1e-05, 9.99e-05, 1e-4, 1.5e-07, 2.5e-12, 5e-324, 1e15, 1e16, 1.2345e17, 1e300, 0.1, 1 / 3]
TEXT = st.text(st.characters(exclude_categories=["Cs"]), max_size=10)  # a lone surrogate is not UTF-8 (below)


@pytest.mark.parametrize("cls", MESSAGES, ids=IDS)
@PROPS
@given(data=st.data())
def test_bytes_are_the_old_encoders_for_any_valid_message(cls: type, data: st.DataObject) -> None:
    msg = data.draw(valid_message(cls))
    assert encode(msg) == old_encoder(msg)


@PROPS
@given(x=st.sampled_from(EDGE_FLOATS) | st.floats(-1e-3, 1e-3) | st.floats(min_value=1e15, allow_infinity=False),
       text=TEXT, key=TEXT, sign=st.sampled_from([1.0, -1.0]))
def test_bytes_are_the_old_encoders_where_msgspec_writes_otherwise(x: float, text: str, key: str, sign: float) -> None:
    """Floats below 1e-4 or from 1e16 (msgspec: 1e-5 / 1e16, json.dumps: 1e-05 / 1e+16), non-ASCII and control
    characters in free text (msgspec: raw UTF-8, json.dumps: \\uXXXX)."""
    e = Estimate(1, "v1", 0, "gcs", "ml", 40.0, 29.0, 3, cov_en_m2=sign * x, p0_dbm=sign * x, calibration_source=text)
    s = ServiceStatus(1, "v1", "ingest", "i", {key: 1, "n": 2}, version=text)
    for msg in (e, s):
        assert encode(msg) == old_encoder(msg)
        assert decode(type(msg), encode(msg)) == msg


def test_msgspec_own_notation_is_what_py_compat_rewrites() -> None:
    """What msgspec alone writes (the reason for PY_COMPAT): same digits, another notation, raw UTF-8."""
    e = Estimate(1, "v1", 0, "gcs", "ml", 40.0, 29.0, 3, p0_dbm=1e-05, d0_m=1e16, calibration_source="é")
    raw = msgspec.json.encode(e)
    assert b'"p0_dbm":0.00001,"d0_m":1e16,' in raw and '"é"'.encode() in raw
    ours = encode(e)
    assert b'"p0_dbm":1e-05,"d0_m":1e+16,' in ours and b'"\\u00e9"' in ours
    assert decode(Estimate, raw) == decode(Estimate, ours) == e


# -- the int/float rule -----------------------------------------------------------------------------------------
GOOD: dict[str, Any] = {"t_ns": 1_700_000_000_000_000_000, "vehicle": "v1", "channel": 3, "lat": 40.8, "lon": 29.36,
                        "alt_m": 150.0, "rel_alt_m": 100.0, "rssi_dbm": -71.5, "roll_deg": None, "pitch_deg": None,
                        "yaw_deg": None}


@pytest.mark.parametrize("value", [3.0, 3.5, "3", True, 1e15, None])
def test_an_integer_field_takes_integer_literals_only(value: Any) -> None:
    assert decode(RssiSample, json.dumps(GOOD)).channel == 3
    with pytest.raises(MessageError, match="field 'channel': Expected `int`"):
        decode(RssiSample, json.dumps({**GOOD, "channel": value}))


@pytest.mark.parametrize(("literal", "value"), [(b"40", 40.0), (b"40.0", 40.0), (b"4e1", 40.0), (b"-0", 0.0)])
def test_a_number_field_takes_any_json_number_and_holds_a_float(literal: bytes, value: float) -> None:
    payload = json.dumps({**GOOD, "lat": 0.5}).encode().replace(b'"lat": 0.5', b'"lat": ' + literal)
    lat = decode(RssiSample, payload).lat
    assert type(lat) is float and lat == value


@pytest.mark.parametrize("payload", [b"\xef\xbb\xbf" + json.dumps(GOOD).encode(), json.dumps(GOOD).encode("utf-16")],
                         ids=["utf-8 BOM", "utf-16"])
def test_json_must_be_utf_8_without_a_byte_order_mark(payload: bytes) -> None:
    """Python's json.loads (the old decoder) accepted these; no rssiloc producer ever wrote them."""
    with pytest.raises(MessageError):
        decode(RssiSample, payload)


# -- every encode validates -------------------------------------------------------------------------------------
@pytest.mark.parametrize("changes", [{"rssi_dbm": math.nan}, {"rssi_dbm": math.inf}, {"roll_deg": math.nan},
                                     {"yaw_deg": -math.inf}, {"channel": 1.5}, {"channel": 3.0}, {"channel": True},
                                     {"t_ns": 2**63}, {"t_ns": 2**64}, {"lat": 91.0}, {"vehicle": "a/b"},
                                     {"vehicle": "v1\n"}, {"lat": "40"}, {"lat": None}])
def test_encode_refuses_what_a_receiver_would_reject(changes: dict[str, Any]) -> None:
    msg = RssiSample(**{**GOOD, **changes})
    with pytest.raises(MessageError):
        encode(msg)


def test_numpy_float64_is_written_as_its_float_other_numpy_scalars_are_refused_as_before() -> None:
    """numpy.float64 is a float (what the estimator's arithmetic returns): json.dumps wrote it, so must we; numpy.int64
    and float32 are not int/float, and the old codec refused them too."""
    import numpy as np

    e = Estimate(1, "v1", 0, "gcs", "ml", 40.5, 29.0, 3, radius95_m=1.5e-07, cov_en_m2=-2.25)
    np_e = msgspec.structs.replace(e, lat=np.float64(40.5), radius95_m=np.float64(1.5e-07), cov_en_m2=np.float64(-2.25))
    assert encode(np_e) == encode(e) == old_encoder(e)
    for bad in ({"n_samples": np.int64(3)}, {"lat": np.float32(40.5)}, {"radius95_m": np.float64("nan")}):
        with pytest.raises(MessageError):
            encode(msgspec.structs.replace(e, **bad))


def test_encode_names_the_non_finite_field() -> None:
    with pytest.raises(MessageError, match="field 'roll_deg': not a finite number"):
        encode(RssiSample(**{**GOOD, "roll_deg": math.nan}))  # msgspec alone writes a valid null here
    with pytest.raises(MessageError, match="field 'rssi_dbm': not a finite number"):
        encode(RssiSample(**{**GOOD, "rssi_dbm": -math.inf}))


def test_encode_checks_nested_messages_counters_and_text() -> None:
    tx = TransmitterTruth(0, "target", 40.8, 29.36, math.nan, -55.0, 100.0, 2.5, 4.0)
    for bad in (SimTruth(1, "v1", "demo", 3, (tx,)), SimTruth(1, "v1", "demo", 3, (), loiter_radius_m=math.nan),
                ServiceStatus(1, "v1", "ingest", "i", {"a": -1}),
                Estimate(1, "v1", 0, "gcs", "ml", 40.0, 29.0, 3, calibration_source="\ud800")):  # not UTF-8
        with pytest.raises(MessageError):
            encode(bad)


def test_bus_publish_validates_before_anything_is_sent() -> None:
    """No unchecked path: ingest's publish is the bus's, which encodes (and so validates) every message."""
    import inspect

    from rssiloc.services.runtime.bus.zenoh_bus import Bus

    assert "check" not in inspect.signature(Bus.publish).parameters
    assert "check" not in inspect.signature(encode).parameters
    bus = Bus(None)  # type: ignore[arg-type]  # a message that fails validation never reaches the session
    with pytest.raises(MessageError):
        bus.publish("rssiloc/v1/rssi/3", RssiSample(**{**GOOD, "rssi_dbm": math.nan}))


# -- size and depth ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("cls", MESSAGES, ids=IDS)
def test_a_deeply_nested_value_in_any_field_is_one_message_error(cls: type) -> None:
    """Typed decoding stops at the first value of the wrong type: no recursion, whatever the depth (a json.loads
    based decoder needed a depth scan first)."""
    deep = "[" * 30_000 + "]" * 30_000
    for f in msgspec.structs.fields(cls):
        with pytest.raises(MessageError):
            decode(cls, '{"' + f.name + '":' + deep + "}")


@pytest.mark.parametrize("payload", ['{"vehicle":"\ud800"}', memoryview(b"{"), bytearray(b"\xff"), b'{"t_ns":1e999}'],
                         ids=["lone surrogate in a str", "memoryview", "bytearray", "beyond float range"])
def test_any_payload_type_fails_as_a_message_error(payload: Any) -> None:
    with pytest.raises(MessageError):
        decode(RssiSample, payload)


def test_payload_size_is_capped_before_parsing() -> None:
    big = json.dumps({**GOOD, "vehicle": "x" * (validation.MAX_PAYLOAD_BYTES + 1)})
    with pytest.raises(MessageError, match="more than the 65536"):
        decode(RssiSample, big)
    with pytest.raises(MessageError, match="more than the 65536"):
        encode(ServiceStatus(1, "v1", "s", "i", {f"c{i:06d}": i for i in range(5000)}))


# -- JSON Schema ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("cls", MESSAGES, ids=IDS)
def test_jsonschema_is_self_contained_and_says_what_decode_checks(cls: type) -> None:
    schema = validation.jsonschema_of(cls)
    text = json.dumps(schema)
    assert schema["$schema"] == validation.DRAFT and "$ref" not in text and "$defs" not in text
    assert "\\\\A" not in text and "\\\\Z" not in text  # ^..$ (ECMA-262), as the files had
    # nullable fields sit under allOf, closed by unevaluatedProperties (issue 16: Foxglove's parser reads properties)
    closed = schema.get("additionalProperties", schema.get("unevaluatedProperties"))
    assert closed is False and schema["title"] == cls.__name__
    declared = {**schema["properties"], **schema.get("allOf", [{}])[0].get("properties", {})}
    fields = msgspec.structs.fields(cls)
    assert sorted(declared, key=[f.name for f in fields].index) == [f.name for f in fields]
    assert schema["required"] == [f.name for f in fields if f.required]
    assert all(p.get("description") for p in declared.values())

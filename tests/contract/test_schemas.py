"""Messages: the JSON Schema files mirror the Structs, and decode rejects exactly what the schema rejects."""

from __future__ import annotations

import json
import math

import jsonschema
import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rssiloc.schemas import export
from rssiloc.schemas.messages import (
    MESSAGES,
    Calibration,
    Estimate,
    GuidanceCommand,
    RssiSample,
    ServiceStatus,
    SimTruth,
    TransmitterTruth,
    VehiclePosition,
)
from rssiloc.schemas.validation import MessageError, decode, encode

SAMPLE = RssiSample(t_ns=1_700_000_000_000_000_000, vehicle="v1", channel=3, lat=40.8, lon=29.36,
                    alt_m=150.0, rel_alt_m=100.0, rssi_dbm=-71.5)
EXAMPLES = [
    SAMPLE,
    VehiclePosition(1, "v1", 40.8, 29.36, 150.0, 100.0, 1.0, -2.0, 0.5, 270.0),
    Calibration(1, "v1", 0, -55.0, 100.0, 2.7, 4.0, 120, "first-loiter", 0.4, 0.05, False),
    Estimate(1, "v1", 0, "gcs", "paper", 40.8, 29.36, 500, iteration=10, iteration_error=12.5, n_nodes=14),
    ServiceStatus(1, "v1", "ingest", "host-1", {"published_rssi": 10, "rejected_bad_crc": 2}),
    SimTruth(1, "v1", "demo", 3, (TransmitterTruth(0, "target", 40.8, 29.36, 2.0, -55.0, 100.0, 2.5, 4.0),
                                  TransmitterTruth(7, "beacon", 40.79, 29.35, 2.0, -55.0, 100.0, 2.5, 4.0)),
             40.79, 29.35, 250.0, 10, 20),
]


def test_nested_messages_are_validated_too() -> None:
    good = json.loads(encode(EXAMPLES[-1]))
    good["transmitters"][1]["lat"] = 123.0
    with pytest.raises(MessageError, match=r"field 'transmitters\[1\].lat': Expected `float` <= 90.0"):
        decode(SimTruth, json.dumps(good))


@pytest.mark.parametrize("cls", MESSAGES, ids=lambda c: c.__name__)
def test_schema_file_is_up_to_date(cls: type) -> None:
    assert export.schema_path(cls).read_text() == export.render(cls), "run `make schemas`"


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
def test_roundtrip_and_schema_accepts(msg: object) -> None:
    payload = encode(msg)
    assert decode(type(msg), payload) == msg
    jsonschema.validate(json.loads(payload), json.loads(export.schema_path(type(msg)).read_text()))


@pytest.mark.parametrize(
    ("payload", "why"),
    [
        (b"not json", "JSON is malformed"),
        (b"[1, 2]", "Expected `object`, got `array`"),
        (b'{"t_ns": 1}', "missing required field"),
        (json.dumps({**msgspec.structs.asdict(SAMPLE), "rssi_dbm": "loud"}).encode(), "Expected `float`, got `str`"),
        (json.dumps({**msgspec.structs.asdict(SAMPLE), "channel": True}).encode(), "Expected `int`, got `bool`"),
        (json.dumps({**msgspec.structs.asdict(SAMPLE), "channel": 1.5}).encode(), "Expected `int`, got `float`"),
        (json.dumps({**msgspec.structs.asdict(SAMPLE), "lat": 91.0}).encode(), "field 'lat': Expected `float` <= 90.0"),
        (json.dumps({**msgspec.structs.asdict(SAMPLE), "vehicle": "a/b"}).encode(), "matching regex"),
        (json.dumps({**msgspec.structs.asdict(SAMPLE), "extra": 1}).encode(), "unknown field `extra`"),
        (json.dumps({**msgspec.structs.asdict(SAMPLE), "rssi_dbm": math.nan}).encode(), "malformed"),  # NaN
        (json.dumps({**msgspec.structs.asdict(SAMPLE), "rssi_dbm": math.inf}).encode(), "malformed"),  # Infinity
        (b"\xff\xfe", "JSON is malformed"),
    ],
)
def test_decode_rejects_with_a_clear_error(payload: bytes, why: str) -> None:
    with pytest.raises(MessageError, match=why):
        decode(RssiSample, payload)


def test_sample_from_before_the_attitude_fields_still_decodes() -> None:
    """Recordings and publishers from before roll/pitch/yaw were added (optional, null default) stay readable; an
    attitude out of its range is refused like any other field."""
    old = {k: v for k, v in msgspec.structs.asdict(SAMPLE).items() if k not in ("roll_deg", "pitch_deg", "yaw_deg")}
    msg = decode(RssiSample, json.dumps(old).encode())
    assert msg.roll_deg is None and msg.pitch_deg is None and msg.yaw_deg is None and msg.rssi_dbm == SAMPLE.rssi_dbm
    with_att = decode(RssiSample, json.dumps({**old, "roll_deg": 31.5, "pitch_deg": -3.0, "yaw_deg": 270.0}).encode())
    assert (with_att.roll_deg, with_att.pitch_deg, with_att.yaw_deg) == (31.5, -3.0, 270.0)
    with pytest.raises(MessageError, match=r"field 'pitch_deg': Expected `float` <= 90\.0"):
        decode(RssiSample, json.dumps({**old, "pitch_deg": 95.0}).encode())


def test_encode_refuses_what_a_receiver_would_reject() -> None:
    with pytest.raises(MessageError, match="not a finite number"):
        encode(msgspec.structs.replace(SAMPLE, rssi_dbm=math.nan))


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
json_values = st.one_of(st.none(), st.booleans(), st.integers(-(2**70), 2**70), finite, st.text(max_size=8))


@settings(max_examples=300, deadline=None)
@given(st.fixed_dictionaries({}, optional={name: json_values for name in
                                           [f.name for f in msgspec.structs.fields(RssiSample)]}))
def test_decode_agrees_with_jsonschema(data: dict[str, object]) -> None:
    """Our decoder and a reference JSON Schema validator accept and reject the same documents, but for the one rule
    JSON Schema cannot state: an integer field takes integer literals only (JSON Schema counts 3.0 as an integer)."""
    schema = json.loads(export.schema_path(RssiSample).read_text())
    schema_ok = jsonschema.Draft202012Validator(schema).is_valid(data)
    try:
        decode(RssiSample, json.dumps(data))
        ours = True
    except MessageError:
        ours = False
    integral_float = any(isinstance(v := data.get(k), float) and v.is_integer() for k in ("t_ns", "channel"))
    assert ours == schema_ok or (schema_ok and integral_float), data


def test_guidance_command_grew_an_optional_source_and_authenticator() -> None:
    """Issue 24 item 2: schemas only grow. A command of the old shape (no source, no auth) still decodes, to None for
    both; the authenticator is 64 lowercase hex digits or null, in the schema file as in the Struct."""
    old = {"t_ns": 1, "vehicle": "v1", "seq": 3, "lat": 40.8, "lon": 29.36, "rel_alt_m": 40.0, "loiter_radius_m": 0.0,
           "speed_mps": None, "channel": 0}
    cmd = decode(GuidanceCommand, json.dumps(old))
    assert (cmd.source, cmd.auth) == (None, None)
    schema = json.loads(export.schema_path(GuidanceCommand).read_text())
    new = {**old, "source": "planner-1", "auth": "ab" * 32}
    jsonschema.validate(new, schema)
    assert decode(GuidanceCommand, json.dumps(new)).auth == "ab" * 32
    for bad in ("AB" * 32, "ab" * 31, "zz" * 32):
        with pytest.raises(MessageError, match="auth"):
            decode(GuidanceCommand, json.dumps({**new, "auth": bad}))
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate({**new, "auth": bad}, schema)

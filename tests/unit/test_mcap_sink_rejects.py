"""McapSink never writes half a record: hostile payloads, keys and times are RecordRejected (nothing written) and the
file reads to its end with every valid message; an existing file is never opened for writing."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample
from rssiloc.schemas.validation import encode
from rssiloc.services.recorder.mcap_sink import McapSink, RecordRejected, free_path, source_time_ns

pytestmark = pytest.mark.timeout(120)
JSON_RSSI = "application/json;RssiSample"


def sample(i: int) -> RssiSample:
    return RssiSample(1_700_000_000_000_000_000 + i * 1_000_000, "v1", 0, 40.8, 29.36, 150.0, 100.0, -70.0)


def read_all(path: Path) -> list[tuple[str, bytes, int, int]]:
    """Every message, through the mcap library's own reader with CRCs checked (summary and index must be valid)."""
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        rows = reader.iter_messages(log_time_order=False)  # file order: the order written
        return [(c.topic, m.data, m.publish_time, m.log_time) for _s, c, m in rows]


def write_or_reject(sink: McapSink, key: str, encoding: str, payload: bytes, log_time: int) -> bool:
    try:
        sink.write(key, encoding, payload, log_time)
    except RecordRejected:
        return False
    return True


@pytest.mark.parametrize("t_ns", [2**64, 2**64 + 5, 2**70, -1, True, 1.5e18, "1", None, 10**400])
def test_source_time_outside_u64_falls_back_to_log_time(t_ns: object) -> None:
    payload = json.dumps({"t_ns": t_ns}).encode() if t_ns != 10**400 else b'{"t_ns": 1' + b"0" * 400 + b"}"
    assert source_time_ns(payload, 42) == 42


def test_source_time_survives_deep_and_huge_payloads() -> None:
    assert source_time_ns(b"[" * 10_000 + b"]" * 10_000, 7) == 7  # 10 kB nested JSON: RecursionError before
    assert source_time_ns(b'{"t_ns": 5, "pad": "' + b"x" * 200_000 + b'"}', 7) == 7  # too large to parse
    assert source_time_ns(b'{"t_ns": 5}', 7) == 5
    assert source_time_ns(b"\xff\xfe", 7) == 7


def test_hostile_messages_then_valid_ones_all_valid_read_back(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    hostile = [
        (keys.rssi("v1", 0), JSON_RSSI, b'{"t_ns": 18446744073709551616}', 1),  # t_ns = 2^64: struct.error before
        (keys.rssi("v1", 0), JSON_RSSI, b"[" * 10_000 + b"]" * 10_000, 2),
        ("rssiloc/v1/\udcff", "text/plain", b"x", 3),  # a key UTF-8 cannot encode
        ("rssiloc/v1/raw", "text/\ud800", b"x", 4),  # so is this encoding
        ("rssiloc/v1/raw", "application/json;\udc80", b"{}", 5),  # and this schema name
        ("rssiloc/v1/raw", "text/plain", b"x", 2**64),  # a log time MCAP cannot hold
        ("rssiloc/v1/raw", "text/plain", b"x", -1),
        ("rssiloc/v1/raw", "text/plain", b"x" * (17 * 1024 * 1024), 6),  # over MAX_RECORD_BYTES
    ]
    with McapSink(path, chunk_size=4_000) as sink:
        results = [write_or_reject(sink, *h) for h in hostile]
        for i in range(200):
            assert write_or_reject(sink, keys.rssi("v1", 0), JSON_RSSI, encode(sample(i)), 10 + i)
    # the first two are recorded (they are bytes on the bus; their publish_time falls back to the log time)
    assert results == [True, True, False, False, False, False, False, False]
    rows = read_all(path)
    assert len(rows) == 202 and sink.messages == 202
    assert rows[0][2] == rows[0][3] == 1 and rows[1][2] == rows[1][3] == 2
    assert [json.loads(d)["t_ns"] for _k, d, _p, _l in rows[2:]] == [sample(i).t_ns for i in range(200)]


def test_existing_file_is_never_opened(tmp_path: Path) -> None:
    path = tmp_path / "flight.mcap"
    path.write_bytes(b"precious")
    (tmp_path / "flight-1.mcap").write_bytes(b"also precious")
    with McapSink(path) as sink:
        sink.write("rssiloc/v1/raw", "text/plain", b"new", 1)
    assert path.read_bytes() == b"precious" and (tmp_path / "flight-1.mcap").read_bytes() == b"also precious"
    assert sink.paths == [tmp_path / "flight-2.mcap"]
    assert [r[1] for r in read_all(sink.paths[0])] == [b"new"]
    assert free_path(path) == tmp_path / "flight-3.mcap"


def test_split_files_never_overwrite(tmp_path: Path) -> None:
    base = tmp_path / "rec.mcap"
    (tmp_path / "rec-0000.mcap").write_bytes(b"old first")
    with McapSink(base, split_bytes=20_000, chunk_size=4_000) as sink:
        # a file that appears where a later split file goes is not truncated either
        (tmp_path / "rec-1-0001.mcap").write_bytes(b"in the way")
        for i in range(1_500):
            sink.write(keys.rssi("v1", 0), JSON_RSSI, encode(sample(i)), i)
            if i % 50 == 0:
                sink.flush()
    assert (tmp_path / "rec-0000.mcap").read_bytes() == b"old first"
    assert (tmp_path / "rec-1-0001.mcap").read_bytes() == b"in the way"
    assert sink.paths[0] == tmp_path / "rec-1-0000.mcap" and len(sink.paths) > 2
    assert sink.paths[1] == tmp_path / "rec-1-0001-1.mcap"
    assert sum(len(read_all(p)) for p in sink.paths) == 1_500


VALID = [encode(sample(i)) for i in range(8)]
mutated = st.tuples(st.sampled_from(VALID), st.integers(0, 300), st.binary(min_size=0, max_size=8)).map(
    lambda t: t[0][:t[1]] + t[2] + t[0][t[1] + len(t[2]):])
hostile_payloads = st.one_of(
    st.binary(max_size=300), mutated,
    st.integers(-(2**70), 2**70).map(lambda t: json.dumps({"t_ns": t}).encode()),
    st.integers(1, 3000).map(lambda n: b"[" * n + b"]" * n),
    st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
                 lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=4), c, max_size=3),
                 max_leaves=20).map(lambda v: json.dumps({"t_ns": v}).encode()),
)
any_text = st.text(st.one_of(st.characters(), st.characters(min_codepoint=0xD800, max_codepoint=0xDFFF)),
                   max_size=20)  # surrogates too: strings UTF-8 cannot encode
hostile_keys = st.one_of(st.sampled_from([keys.rssi("v1", 0), "rssiloc/v1/position", "a"]), any_text)
hostile_encodings = st.one_of(st.sampled_from([JSON_RSSI, "application/json", "application/json;", "text/plain", ""]),
                              any_text.map(lambda t: "application/json;" + t), any_text)
hostile_times = st.one_of(st.integers(0, 2**64 - 1), st.integers(-(2**66), 2**66))
op = st.one_of(
    st.tuples(hostile_keys, hostile_encodings, hostile_payloads, hostile_times),
    st.integers(0, len(VALID) - 1).map(lambda i: (keys.rssi("v1", 0), JSON_RSSI, VALID[i], 1_000 + i)),
)


def encodable(text: str) -> bool:
    try:
        text.encode()
    except UnicodeError:
        return False
    return True


@settings(max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ops=st.lists(op, min_size=1, max_size=40))
def test_fuzz_write_path(tmp_path_factory: pytest.TempPathFactory, ops: list[tuple[str, str, bytes, int]]) -> None:
    path = tmp_path_factory.mktemp("fuzz") / "f.mcap"
    accepted = []  # (key, payload, the publish time it must have when it is a valid sample, else None)
    with McapSink(path, chunk_size=2_000) as sink:
        for key, encoding, payload, log_time in ops:
            if write_or_reject(sink, key, encoding, payload, log_time):  # never raises anything else
                t_ns = json.loads(payload)["t_ns"] if payload in VALID else None
                accepted.append((key, payload, t_ns if encoding.startswith("application/json") else log_time))
            if len(accepted) % 7 == 3:
                sink.flush()
    rows = read_all(path)  # reads to the end, CRCs checked
    assert [(k, d) for k, d, _p, _l in rows] == [(k, d) for k, d, _t in accepted]
    for (_k, d, publish, log_time), (_, _, expected) in zip(rows, accepted, strict=True):
        if d in VALID:
            assert publish == expected
        assert 0 <= publish < 2**64 and 0 <= log_time < 2**64
    # every valid message is recorded
    valid = [p for k, e, p, t in ops if p in VALID and 0 <= t < 2**64 and k == keys.rssi("v1", 0) and encodable(e)]
    assert [d for k, d, _p, _l in rows if d in VALID and k == keys.rssi("v1", 0)] == valid

"""McapSink: what is written reads back with the mcap library, schema by encoding, publish_time = t_ns."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.reader import make_reader

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample
from rssiloc.schemas.validation import encode
from rssiloc.services.recorder.mcap_sink import McapSink


def sample(i: int) -> RssiSample:
    t_ns = 1_700_000_000_000_000_000 + i * 1_000_000_000
    return RssiSample(t_ns, "v1", i % 2, 40.8, 29.36, 150.0, 100.0, -70.0 - i % 50)


def test_written_messages_read_back(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    with McapSink(path) as sink:
        for i in range(10):
            msg = sample(i)
            sink.write(keys.rssi("v1", msg.channel), "application/json;RssiSample", encode(msg), log_time_ns=5_000 + i)
        sink.write("rssiloc/v1/raw", "text/plain", b"hello", log_time_ns=99_999)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 11
        rows = list(reader.iter_messages(log_time_order=True))
    topics = {c.topic for _s, c, _m in rows}
    assert topics == {keys.rssi("v1", 0), keys.rssi("v1", 1), "rssiloc/v1/raw"}
    for schema, channel, message in rows[:10]:
        assert schema is not None and schema.name == "RssiSample" and schema.encoding == "jsonschema"
        assert json.loads(schema.data)["title"] == "RssiSample"
        assert channel.message_encoding == "json"
        assert message.publish_time == json.loads(message.data)["t_ns"]
    schema, channel, message = rows[10]
    assert schema is None and channel.message_encoding == "text/plain" and message.data == b"hello"
    assert message.publish_time == message.log_time == 99_999


def test_rotation_by_size(tmp_path: Path) -> None:
    with McapSink(tmp_path / "rec.mcap", split_bytes=20_000, chunk_size=4_000) as sink:
        for i in range(2_000):
            msg = sample(i)
            sink.write(keys.rssi("v1", msg.channel), "application/json;RssiSample", encode(msg), log_time_ns=i)
            if i % 50 == 0:
                sink.flush()
    assert len(sink.paths) > 1
    total = 0
    for path in sink.paths:
        with open(path, "rb") as f:
            total += sum(1 for _ in make_reader(f).iter_messages())
    assert total == 2_000

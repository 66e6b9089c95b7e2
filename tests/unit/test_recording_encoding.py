"""MCAP readers honour a channel's declared message encoding (issue 24 item 7): a payload on a channel that says
cbor (or protobuf) is refused and counted, never parsed as JSON because its schema is named like an rssiloc
message; JSON channels are read as before."""

from __future__ import annotations

from pathlib import Path

from mcap.writer import Writer

from rssiloc.schemas.messages import RssiSample
from rssiloc.schemas.validation import encode
from rssiloc.services.offline.loaders import load_mcap

T0 = 1_750_000_000 * 10**9


def write(path: Path, encodings: list[str]) -> None:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        schema = w.register_schema("RssiSample", "jsonschema", b"{}")
        for k, enc in enumerate(encodings):
            ch = w.register_channel(f"rssiloc/v1/rssi/{k}", enc, schema)
            s = RssiSample(T0, "v1", k, 35.7, -78.6, 140.0, 40.0, -60.0)
            w.add_message(ch, T0, encode(s), T0)
        w.finish()


def test_only_json_channels_are_read_as_json(tmp_path: Path) -> None:
    path = tmp_path / "mixed.mcap"
    write(path, ["json", "cbor", "protobuf"])
    loaded = load_mcap(path)
    assert loaded.columns.n == 1 and set(loaded.columns.channel.tolist()) == {0}
    assert loaded.rejected["bad_message"] == 2

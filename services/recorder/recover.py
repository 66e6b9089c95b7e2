"""`rssiloc recover FILE.mcap [--out FIXED.mcap]`: rewrite a truncated recording into a complete MCAP file.

A recorder killed mid-write leaves a file without summary or footer, possibly with half a chunk at the end. Its
records are read in order until the first one that is incomplete or fails its CRC; every complete message before
that is written, with its schema and channel, into a new file with an index and summary. The input is never
modified; the default output is FILE.recovered.mcap.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from services.runtime.service import add_common_args, setup_logging

log = logging.getLogger("rssiloc.recover")


@dataclass
class RecoveryResult:
    messages: int
    channels: int
    complete: bool  # the input had a footer: nothing was lost
    stopped_by: str | None  # why reading stopped early, if it did


def recover(src: Path, dst: Path) -> RecoveryResult:
    """Copy every complete message of `src` (possibly truncated) into a new, complete MCAP `dst`."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    out_schema: dict[int, int] = {}
    out_channel: dict[int, int] = {}
    count = 0
    complete = False
    stopped_by: str | None = None
    with open(src, "rb") as inp, open(dst, "wb") as out:
        writer = Writer(out, compression=CompressionType.ZSTD)
        writer.start(profile="rssiloc", library="rssiloc recover")
        try:
            for record in StreamReader(inp, validate_crcs=True, record_size_limit=64 * 1024 * 1024).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    channel = channels.get(record.channel_id)
                    if channel is None:
                        continue  # a message whose channel record was lost cannot be interpreted
                    if channel.id not in out_channel:
                        schema_id = 0
                        if channel.schema_id:
                            if channel.schema_id not in out_schema:
                                s = schemas[channel.schema_id]
                                out_schema[channel.schema_id] = writer.register_schema(s.name, s.encoding, s.data)
                            schema_id = out_schema[channel.schema_id]
                        out_channel[channel.id] = writer.register_channel(
                            channel.topic, channel.message_encoding, schema_id, dict(channel.metadata))
                    writer.add_message(out_channel[channel.id], record.log_time, record.data, record.publish_time,
                                       record.sequence)
                    count += 1
            complete = True
        except Exception as exc:  # EndOfFile, bad CRC, garbage length: the end of what can be trusted
            stopped_by = f"{type(exc).__name__}: {exc}"
        finally:
            writer.finish()
    return RecoveryResult(count, len(out_channel), complete, stopped_by)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rssiloc recover", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("file", type=Path, metavar="FILE.mcap")
    parser.add_argument("--out", type=Path, default=None, help="output file (default: FILE.recovered.mcap)")
    add_common_args(parser, zenoh_flags=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level)
    if not args.file.is_file():
        log.error("no such file: %s", args.file)
        return 2
    dst = args.out or args.file.with_suffix(".recovered.mcap")
    try:
        result = recover(args.file, dst)
    except OSError as exc:
        log.error("%s", exc)
        return 2
    note = "file was complete" if result.complete else f"stopped at the damaged tail ({result.stopped_by})"
    print(f"recovered {result.messages} messages on {result.channels} channels into {dst}; {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""`rssiloc recover FILE.mcap [--out FIXED.mcap] [--force]`: salvage a damaged recording into a complete MCAP file.

A recorder killed mid-write leaves a file without summary or footer, possibly with half a chunk at the end; a disk
or a copy may corrupt a chunk in the middle. Every chunk's CRC is checked: a corrupted chunk is reported and skipped,
and reading resumes at the next valid chunk, so every intact message before AND after the damage is written, with
its schema and channel, into a new file with an index and summary (services/runtime/recording.py walks the file).

The input is never modified: `--out` may not be the input (same path or same file), and an existing `--out`
(default FILE.recovered.mcap) is refused unless `--force`; the output is written beside it under a temporary name
and renamed into place only when complete. Exit status: 0 when messages were recovered (the line says what was
lost), 1 when the input holds nothing to recover (empty, not an MCAP, no intact message), 2 for a usage error
(missing input, `--out` the input or existing without `--force`).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from mcap.writer import CompressionType, Writer

from rssiloc import __version__
from rssiloc.services.runtime.bus.service import add_common_args, setup_logging
from rssiloc.services.runtime.recording import RecordingError, RecordingScan

log = logging.getLogger("rssiloc.recover")


@dataclass
class RecoveryResult:
    messages: int
    channels: int
    complete: bool  # the input was intact: nothing was lost
    stopped_by: str | None  # what was skipped or lost, if anything
    bad_chunks: int = 0


class NothingToRecover(RecordingError):
    """The input holds no intact message (or is not an MCAP at all)."""


def recover(src: Path, dst: Path) -> RecoveryResult:
    """Copy every intact message of `src` (truncated, or with corrupted chunks) into a new, complete MCAP `dst`,
    which must not exist (it is created exclusively). NothingToRecover when there is nothing to copy (then `dst` is
    not left behind)."""
    scan = RecordingScan(src)
    out_schema: dict[int, int] = {}
    out_channel: dict[int, int] = {}
    count = 0
    with open(dst, "xb") as out:
        try:
            writer = Writer(out, compression=CompressionType.ZSTD)
            writer.start(profile="rssiloc", library=f"rssiloc {__version__} recover")
            for schema, channel, log_time, publish_time, sequence, data in scan.messages():
                if channel.id not in out_channel:
                    schema_id = 0
                    if schema is not None:
                        if schema.id not in out_schema:
                            out_schema[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
                        schema_id = out_schema[schema.id]
                    out_channel[channel.id] = writer.register_channel(
                        channel.topic, channel.message_encoding, schema_id, dict(channel.metadata))
                writer.add_message(out_channel[channel.id], log_time, data, publish_time, sequence)
                count += 1
            if count == 0:
                raise NothingToRecover(f"{src}: no intact message to recover ({scan.report.summary()})")
            writer.finish()
        except BaseException:
            out.close()
            with contextlib.suppress(OSError):
                dst.unlink()
            raise
    rep = scan.report
    return RecoveryResult(count, len(out_channel), not rep.damaged, None if not rep.damaged else rep.summary(),
                          rep.bad_chunks)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rssiloc recover", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("file", type=Path, metavar="FILE.mcap")
    parser.add_argument("--out", type=Path, default=None, help="output file (default: FILE.recovered.mcap)")
    parser.add_argument("--force", action="store_true", help="replace an existing --out (never the input)")
    add_common_args(parser, zenoh_flags=False)
    return parser


def same_file(a: Path, b: Path) -> bool:
    """Whether `a` and `b` name one file: the same path once resolved, or the same inode (a hard or symbolic link)."""
    if a.resolve() == b.resolve():
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_paths(src: Path, dst: Path, force: bool) -> str | None:
    """Why recovering `src` into `dst` is refused, or None."""
    if not src.is_file():
        return f"no such file: {src}" if not src.exists() else f"not a regular file: {src}"
    if same_file(src, dst):
        return f"--out {dst} is the input itself: the input is never modified; choose another --out"
    if dst.is_dir():
        return f"--out {dst} is a directory"
    if dst.exists() and not force:
        return f"--out {dst} exists: not overwritten (choose another --out, or --force to replace it)"
    if not dst.parent.is_dir():
        return f"cannot write {dst}: {dst.parent} is not a directory"
    return None


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    dst: Path = args.out or args.file.with_suffix(".recovered.mcap")
    problem = check_paths(args.file, dst, args.force)
    if problem:
        print(f"{parser.prog}: error: {problem}", file=sys.stderr)
        return 2
    # written under a temporary name, renamed into place when complete: an existing --out (with --force) is only
    # replaced by a finished file
    tmp = dst.with_name(f".{dst.name}.{os.getpid()}.partial")
    try:
        result = recover(args.file, tmp)
        os.replace(tmp, dst)
    except RecordingError as exc:
        print(f"{parser.prog}: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        print(f"{parser.prog}: cannot write {dst}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    note = "file was complete" if result.complete else f"damaged input: {result.stopped_by}"
    print(f"recovered {result.messages} messages on {result.channels} channels into {dst}; {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

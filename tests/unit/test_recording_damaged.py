"""The safe reader and `rssiloc recover` on real, damaged MCAP files: a corrupted chunk is reported and skipped, the
intact chunks after it are read and salvaged, the input is never modified, and what is not a recording is refused."""

from __future__ import annotations

import hashlib
import json
import os
import random
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import Writer

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample
from rssiloc.schemas.validation import encode
from rssiloc.services.recorder import recover as recover_cli
from rssiloc.services.recorder.mcap_sink import McapSink
from rssiloc.services.recorder.recover import NothingToRecover, recover
from rssiloc.services.runtime.recording import RecordingError, RecordingScan, read_recording

pytestmark = pytest.mark.timeout(60)
CHUNKS = 5
PER_CHUNK = 40


def t_of(i: int) -> int:
    return 1_700_000_000_000_000_000 + i * 1_000_000


def make_recording(path: Path) -> list[list[int]]:
    """A complete recording of CHUNKS chunks; the t_ns of each chunk's messages."""
    groups = []
    with McapSink(path, chunk_size=10**9) as sink:
        for c in range(CHUNKS):
            group = []
            for j in range(PER_CHUNK):
                i = c * PER_CHUNK + j
                msg = RssiSample(t_of(i), "v1", c % 2, 40.8, 29.36, 150.0, 100.0, -70.0)
                sink.write(keys.rssi("v1", msg.channel), "application/json;RssiSample", encode(msg), 10 + i)
                group.append(t_of(i))
            sink.flush()  # one chunk per group
            groups.append(group)
    return groups


def chunk_spans(path: Path) -> list[tuple[int, int]]:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return sorted((c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes)


def record_offsets(data: bytes) -> dict[int, list[int]]:
    """opcode -> offsets of the top-level records of an intact MCAP file, in order."""
    out: dict[int, list[int]] = {}
    pos = 8
    while pos + 9 <= len(data):
        out.setdefault(data[pos], []).append(pos)
        pos += 9 + int.from_bytes(data[pos + 1:pos + 9], "little")
    return out


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def times_in(path: Path) -> list[int]:
    """t_ns of every message of a complete file, through the mcap library's own reader, CRCs checked."""
    with open(path, "rb") as f:
        return [json.loads(m.data)["t_ns"] for _s, _c, m in make_reader(f, validate_crcs=True).iter_messages()]


def read_until_error(path: Path) -> tuple[list[int], str | None]:
    got: list[int] = []
    try:
        for rec in read_recording(path):
            got.append(rec.message().t_ns)
    except RecordingError as exc:
        return got, str(exc)
    return got, None


@pytest.fixture
def recording(tmp_path: Path) -> tuple[Path, list[list[int]]]:
    path = tmp_path / "flight.mcap"
    groups = make_recording(path)
    assert len(chunk_spans(path)) == CHUNKS
    return path, groups


def flip(path: Path, offset: int) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0xFF
    path.write_bytes(bytes(data))


def test_intact_file_reads_whole_without_error(recording: tuple[Path, list[list[int]]]) -> None:
    path, groups = recording
    got, error = read_until_error(path)
    assert error is None and got == [t for g in groups for t in g]


@pytest.mark.parametrize("where", ["data", "crc", "length"])
def test_corrupted_second_chunk_is_skipped_and_the_rest_salvaged(recording: tuple[Path, list[list[int]]],
                                                                 tmp_path: Path, where: str) -> None:
    path, groups = recording
    start, length = chunk_spans(path)[1]
    # a byte in the compressed data, in the stored CRC, or in the record's length field (garbage length)
    offset = {"data": start + length // 2, "crc": start + 9 + 24, "length": start + 1 + 5}[where]
    flip(path, offset)
    before = digest(path)
    others = [t for k, g in enumerate(groups) if k != 1 for t in g]

    got, error = read_until_error(path)
    assert got == others
    assert error is not None and "corrupted chunk" in error and f"rssiloc recover {path}" in error

    out = tmp_path / "fixed.mcap"
    result = recover(path, out)
    assert result.messages == len(others) and result.bad_chunks == 1 and not result.complete
    assert times_in(out) == others
    assert digest(path) == before  # the input is never modified


def test_truncated_and_crashed_files(recording: tuple[Path, list[list[int]]], tmp_path: Path) -> None:
    path, groups = recording
    spans = chunk_spans(path)
    data = path.read_bytes()
    cut_mid = tmp_path / "cut.mcap"  # killed while writing the fourth chunk
    cut_mid.write_bytes(data[:spans[3][0] + spans[3][1] // 2])
    crashed = tmp_path / "crashed.mcap"  # killed after a flush: every record whole, no summary, no footer
    crashed.write_bytes(data[:spans[3][0]])
    for damaged in (cut_mid, crashed):
        got, error = read_until_error(damaged)
        assert got == [t for g in groups[:3] for t in g]
        assert error is not None and "rssiloc recover" in error and str(damaged) in error
        out = tmp_path / f"{damaged.stem}.fixed.mcap"
        assert recover(damaged, out).messages == 3 * PER_CHUNK
        assert times_in(out) == got
    scan = RecordingScan(crashed)
    assert sum(1 for _ in scan.messages()) == 3 * PER_CHUNK and not scan.report.complete


def not_recordings(tmp_path: Path) -> list[Path]:
    rng = random.Random(3)
    files = {"empty.mcap": b"", "random.mcap": rng.randbytes(5_000), "text.mcap": b"time_s,lat,lon\n1,2,3\n",
             "magic_only.mcap": b"\x89MCAP0\r\n"}
    out = []
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
        out.append(tmp_path / name)
    return out


def test_not_a_recording_is_refused_before_anything(tmp_path: Path) -> None:
    for path in not_recordings(tmp_path):
        with pytest.raises(RecordingError) as err:
            next(iter(read_recording(path)))
        assert str(path) in str(err.value) and "\n" not in str(err.value)
        with pytest.raises(RecordingError):
            recover(path, tmp_path / "out.mcap")
        assert not (tmp_path / "out.mcap").exists()


def test_header_only_recording_has_nothing_to_recover(tmp_path: Path) -> None:
    path = tmp_path / "nothing.mcap"
    McapSink(path).close()  # a complete MCAP with no message
    assert list(read_recording(path)) == []
    with pytest.raises(NothingToRecover):
        recover(path, tmp_path / "out.mcap")
    assert not (tmp_path / "out.mcap").exists()


def test_recover_cli_exit_codes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for path in not_recordings(tmp_path):
        before = digest(path)
        assert recover_cli.main([str(path)]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(path) in err and "Traceback" not in err
        assert not path.with_suffix(".recovered.mcap").exists() and digest(path) == before
    assert recover_cli.main([str(tmp_path / "missing.mcap")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_recover_never_writes_onto_its_input_or_an_existing_file(recording: tuple[Path, list[list[int]]],
                                                                 tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    path, groups = recording
    before = digest(path)
    link = tmp_path / "link.mcap"
    os.link(path, link)
    sym = tmp_path / "sym.mcap"
    sym.symlink_to(path)
    for same in (path, tmp_path / "." / path.name, link, sym):
        assert recover_cli.main([str(path), "--out", str(same), "--force"]) == 2
        assert "is the input itself" in capsys.readouterr().err
    assert digest(path) == before

    existing = tmp_path / "existing.mcap"
    existing.write_bytes(b"keep me")
    assert recover_cli.main([str(path), "--out", str(existing)]) == 2
    assert "exists: not overwritten" in capsys.readouterr().err and existing.read_bytes() == b"keep me"
    default = path.with_suffix(".recovered.mcap")
    default.write_bytes(b"keep me too")
    assert recover_cli.main([str(path)]) == 2 and default.read_bytes() == b"keep me too"
    capsys.readouterr()

    assert recover_cli.main([str(path), "--out", str(existing), "--force"]) == 0
    assert "recovered 200 messages" in capsys.readouterr().out
    assert times_in(existing) == [t for g in groups for t in g] and digest(path) == before
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".partial")]


def test_corrupted_summary_is_reported_and_every_message_still_read(recording: tuple[Path, list[list[int]]],
                                                                    tmp_path: Path) -> None:
    path, groups = recording
    last_start, last_len = chunk_spans(path)[-1]
    flip(path, path.stat().st_size - 60)  # inside the summary section (before the footer), after every chunk
    assert path.stat().st_size - 60 > last_start + last_len
    got, error = read_until_error(path)
    assert got == [t for g in groups for t in g]
    assert error is not None and "summary section corrupted" in error
    out = tmp_path / "fixed.mcap"
    assert recover(path, out).messages == len(got) and times_in(out) == got

@pytest.mark.parametrize("opcode", [0x07, 0x0F, 0x03, 0x0C])  # message index, data end, schema, metadata
def test_a_chunk_whose_opcode_names_another_record_is_reported_not_silently_lost(
        recording: tuple[Path, list[list[int]]], tmp_path: Path, opcode: int) -> None:
    # the chunk keeps its length, so the file still parses record by record: only the summary's chunk index shows
    # that the third chunk is gone (the case hypothesis found: one bit flipped 0x06 -> 0x07)
    path, groups = recording
    start, _length = chunk_spans(path)[2]
    data = bytearray(path.read_bytes())
    data[start] = opcode
    path.write_bytes(bytes(data))
    got, error = read_until_error(path)
    assert set(got) < {t for g in groups for t in g} and set(groups[2]).isdisjoint(got)
    assert error is not None and "1 chunk(s) the summary indexes not found" in error, error
    out = tmp_path / "fixed.mcap"
    result = recover(path, out)
    assert not result.complete and times_in(out) == got


def test_an_unchunked_file_missing_a_message_is_reported(tmp_path: Path) -> None:
    path = tmp_path / "plain.mcap"
    with open(path, "wb") as f:
        w = Writer(f, use_chunking=False)
        w.start()
        channel = w.register_channel(keys.rssi("v1", 0), "json", w.register_schema("RssiSample", "jsonschema", b"{}"))
        for i in range(3):
            w.add_message(channel, t_of(i), encode(RssiSample(t_of(i), "v1", 0, 40.8, 29.36, 150.0, 100.0, -70.0)),
                          t_of(i))
        w.finish()
    assert read_until_error(path) == ([t_of(i) for i in range(3)], None)
    data = bytearray(path.read_bytes())
    data[record_offsets(bytes(data))[0x05][0]] = 0x0C  # the first message now reads as metadata of the same length
    path.write_bytes(bytes(data))
    got, error = read_until_error(path)
    assert got == [t_of(1), t_of(2)]
    assert error is not None and "1 messages the summary counts not found" in error, error


_PRISTINE: dict[str, tuple[bytes, list[list[int]], list[tuple[int, int]]]] = {}


def pristine(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, list[list[int]], list[tuple[int, int]]]:
    """One complete recording (its bytes, its chunks' t_ns, its chunks' spans), made once."""
    if "x" not in _PRISTINE:
        path = tmp_path_factory.mktemp("pristine") / "p.mcap"
        groups = make_recording(path)
        _PRISTINE["x"] = (path.read_bytes(), groups, chunk_spans(path))
    return _PRISTINE["x"]


mutation = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 10**6), st.integers(1, 255)),
    st.tuples(st.just("cut"), st.integers(0, 10**6), st.just(0)),
    st.tuples(st.just("insert"), st.integers(0, 10**6), st.integers(0, 255)),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutations=st.lists(mutation, min_size=1, max_size=4))
def test_fuzz_damaged_files_never_crash_a_reader(tmp_path_factory: pytest.TempPathFactory,
                                                 mutations: list[tuple[str, int, int]]) -> None:
    data, groups, _spans = pristine(tmp_path_factory)
    damaged = bytearray(data)
    for kind, where, value in mutations:
        at = where % (len(damaged) + 1)
        if kind == "flip" and at < len(damaged):
            damaged[at] ^= value
        elif kind == "cut":
            del damaged[at:]
        elif kind == "insert":
            damaged[at:at] = bytes([value])
    path = tmp_path_factory.mktemp("fuzz") / "d.mcap"
    path.write_bytes(bytes(damaged))
    every = {t for g in groups for t in g}
    got, error = read_until_error(path)  # only RecordingError may come out
    assert set(got) <= every and len(got) == len(set(got))  # CRC-checked: nothing invented, nothing doubled
    if bytes(damaged) != data:
        assert error is not None or got == [t for g in groups for t in g]
    out = path.with_name("out.mcap")
    try:
        result = recover(path, out)
    except RecordingError:
        assert not out.exists()
    else:
        assert times_in(out) == got and result.messages == len(got)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(chunk=st.integers(0, CHUNKS - 1), fraction=st.floats(0.2, 0.95), value=st.integers(1, 255))
def test_fuzz_one_bad_chunk_costs_only_that_chunk(tmp_path_factory: pytest.TempPathFactory, chunk: int,
                                                  fraction: float, value: int) -> None:
    data, groups, spans = pristine(tmp_path_factory)
    start, length = spans[chunk]
    damaged = bytearray(data)
    damaged[start + int(length * fraction)] ^= value  # inside the chunk's compressed records
    path = tmp_path_factory.mktemp("fuzz1") / "d.mcap"
    path.write_bytes(bytes(damaged))
    got, error = read_until_error(path)
    if error is None:  # a few zstd bits are unused: the chunk decompresses to the same records, CRC and all
        assert got == [t for g in groups for t in g]
    else:
        assert "corrupted chunk" in error
        assert got == [t for k, g in enumerate(groups) if k != chunk for t in g]

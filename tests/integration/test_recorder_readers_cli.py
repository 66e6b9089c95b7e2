"""Commands as a user runs them: bad recorder flags exit 2 before any file or network work; recover
never writes onto its input or an existing file and refuses what is not a recording; estimate / report / replay on a
file that is not a whole recording print one line naming the file and `rssiloc recover`, exit non-zero, no traceback.

The recorder and replay (services) run as processes; the offline commands (recover, estimate, report) mostly in this
process (tests/support/cli_run.py: an interpreter's start-up was most of their time), each with a case through the
console entry.
"""

from __future__ import annotations

import hashlib
import random
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from rssiloc.schemas import keys
from rssiloc.schemas.messages import RssiSample
from rssiloc.schemas.validation import encode
from rssiloc.services.recorder.mcap_sink import McapSink
from tests.harness import REPO, child_env, free_port
from tests.support.cli_run import run_in_process

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]
T0 = 1_714_554_000_000_000_000
CONSOLE_CASE = "truncated"  # the file estimate and report read through the console entry; the others in-process


def rssiloc(*argv: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rssiloc", *argv], cwd=REPO, env=child_env(),
                          capture_output=True, text=True, timeout=timeout)


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def listing(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def bad_recorder_flags(tmp: Path) -> list[list[str]]:
    blocker = tmp / "blocker"
    blocker.write_text("x")
    (tmp / "adir").mkdir()
    out = str(tmp / "new" / "rec.mcap")
    return [["--out", out, "--keys", "rssiloc//x"], ["--out", out, "--keys", ""], ["--out", out, "--recover", "a//b"],
            ["--out", out, "--split-mb", "-1"], ["--out", out, "--split-mb", "inf"], ["--out", out, "--flush-s", "0"],
            ["--out", out, "--flush-s", "nan"], ["--out", out, "--status-period-s", "-1"],
            ["--out", str(tmp / "adir")], ["--out", str(blocker / "sub" / "rec.mcap")]]


def test_bad_recorder_flags_exit_2_before_any_file_or_network(tmp_path: Path) -> None:
    # no router anywhere: a client that got as far as opening a session would wait for one, not return at once
    nowhere = f"tcp/127.0.0.1:{free_port()}"
    for flags in bad_recorder_flags(tmp_path):
        before = listing(tmp_path)
        t0 = time.monotonic()
        proc = rssiloc("recorder", *flags, "--mode", "client", "--connect", nowhere, timeout=120)
        took = time.monotonic() - t0  # reported, not bounded: returning at all is the proof (a session would wait)
        assert proc.returncode == 2, (flags, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("rssiloc recorder: error: "), (flags, proc.stderr)
        assert listing(tmp_path) == before, flags  # nothing created, not even the parent directory
        print(f"{flags}: exit 2 in {took:.1f} s")


@pytest.fixture
def recording(tmp_path: Path) -> Path:
    """A complete recording of 3 chunks of samples."""
    path = tmp_path / "flight.mcap"
    with McapSink(path, chunk_size=10**9) as sink:
        for i in range(90):
            msg = RssiSample(T0 + i * 10**8, "v1", 0, 40.8 + i * 1e-5, 29.36, 150.0, 100.0, -70.0 - i % 7)
            sink.write(keys.rssi("v1", 0), "application/json;RssiSample", encode(msg), 1_000 + i)
            if i % 30 == 29:
                sink.flush()
    return path


def test_recover_onto_its_input_is_refused(recording: Path) -> None:
    before = digest(recording)
    proc = rssiloc("recover", str(recording), "--out", str(recording))
    assert proc.returncode == 2 and "is the input itself" in proc.stderr
    assert digest(recording) == before


def test_recover_onto_an_existing_out_needs_force(recording: Path, tmp_path: Path) -> None:
    existing = tmp_path / "other.mcap"
    existing.write_bytes(b"another flight")
    proc = run_in_process("recover", str(recording), "--out", str(existing))
    assert proc.returncode == 2 and "--force" in proc.stderr and existing.read_bytes() == b"another flight"
    proc = run_in_process("recover", str(recording), "--out", str(existing), "--force")
    assert proc.returncode == 0 and "recovered 90 messages" in proc.stdout, proc.stderr


def not_whole_recordings(recording: Path, tmp: Path) -> dict[str, Path]:
    data = recording.read_bytes()
    with open(recording, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    third_chunk = sorted(c.chunk_start_offset for c in summary.chunk_indexes)[2]
    files = {"zero-length": b"", "random": random.Random(1).randbytes(4_000), "csv": b"time_s,lat,lon\n1,2,3\n",
             "truncated": data[:len(data) // 2],  # cut inside the second chunk
             "crashed": data[:third_chunk]}  # killed after a flush: whole chunks, no summary, no footer
    out = {}
    for name, content in files.items():
        out[name] = tmp / f"{name}.mcap"
        out[name].write_bytes(content)
    corrupt = bytearray(data)
    corrupt[len(data) // 3] ^= 0x55
    out["corrupted"] = tmp / "corrupted.mcap"
    out["corrupted"].write_bytes(bytes(corrupt))
    return out


def test_recover_of_what_is_not_a_recording_exits_1(recording: Path, tmp_path: Path) -> None:
    files = not_whole_recordings(recording, tmp_path)
    for name in ("zero-length", "random", "csv"):
        proc = run_in_process("recover", str(files[name]))
        assert proc.returncode == 1, (name, proc.stdout, proc.stderr)
        assert proc.stderr.count("\n") == 1 and str(files[name]) in proc.stderr and "Traceback" not in proc.stderr
        assert not files[name].with_suffix(".recovered.mcap").exists()


@pytest.mark.parametrize("command", ["estimate", "report"])
def test_readers_on_files_that_are_not_whole_recordings(recording: Path, tmp_path: Path, command: str) -> None:
    ok = run_in_process(command, str(recording), *(["--out", str(tmp_path / "ok.html")] if command == "report" else []))
    assert "rssiloc recover" not in ok.stderr, ok.stderr
    for name, path in not_whole_recordings(recording, tmp_path).items():
        extra = ["--out", str(tmp_path / f"{name}.html")] if command == "report" else []
        proc = (rssiloc if name == CONSOLE_CASE else run_in_process)(command, str(path), *extra)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode != 0, (name, proc.stdout, proc.stderr)
        assert "Traceback" not in proc.stderr and len(lines) == 1, (name, proc.stderr)
        assert str(path) in lines[0] and "rssiloc recover" in lines[0], (name, lines)
        if name in ("truncated", "crashed", "corrupted"):
            assert f"rssiloc recover {path}" in lines[0]


def test_replay_refuses_what_is_not_an_mcap_before_any_network(recording: Path, tmp_path: Path) -> None:
    nowhere = f"tcp/127.0.0.1:{free_port()}"
    files = not_whole_recordings(recording, tmp_path)
    for name in ("zero-length", "random", "csv"):
        proc = rssiloc("replay", str(files[name]), "--mode", "client", "--connect", nowhere, timeout=30)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1 and str(files[name]) in lines[0], (name, proc.stderr)

"""Benchmarks: each prints its figures under the command that made them (`python -m bench.bench_NAME`)."""

import sys

SKIPPED = 3  # the exit code of a benchmark whose data is absent: not a success, not a crash (bench/__main__ tells)


def skipped(reason: str) -> int:
    """Say why nothing was measured (on stdout and stderr, 'skipped: ...') and return SKIPPED for main()."""
    print(f"skipped: {reason}")
    print(f"skipped: {reason}", file=sys.stderr)
    return SKIPPED

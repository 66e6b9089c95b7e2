"""`make bench`: every benchmark in turn, each printing its figures under the command that made them.

Benchmarks print; they never pass or fail on time. Those that read ../shared/data say "skipped: ..." without it and
exit bench.SKIPPED (3), which this runner lists apart from a crash.
    .venv/bin/python -m bench [NAME ...]     (names: the bench_<name>.py files here; default: all, quick variants)
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from bench import SKIPPED

HERE = Path(__file__).resolve().parent
# the full runs take long (paper table 20 seeds ~12 min, accuracy 30 seeds ~5 min): run them by hand, as in
# docs/results.md
QUICK_ARGS = {"paper_table": ["--quick"], "accuracy": ["--seeds", "5", "--paper-seeds", "1"],
              "ablation": ["--seeds", "3"], "search": ["--seeds", "1", "--scenarios", "afar"],
              "point_choice": ["--seeds", "3"]}


def main(argv: list[str]) -> int:
    names = argv or sorted(p.stem.removeprefix("bench_") for p in HERE.glob("bench_*.py"))
    failed, skipped = [], []
    for name in names:
        cmd = [sys.executable, "-m", f"bench.bench_{name}", *QUICK_ARGS.get(name, [])]
        print(f"\n$ {' '.join(['python', *cmd[1:]])}", flush=True)
        code = subprocess.run(cmd, cwd=HERE.parent).returncode
        if code == SKIPPED:
            skipped.append(name)
        elif code != 0:
            failed.append(name)
    if skipped:
        print(f"\nbenchmarks skipped (their data is absent): {', '.join(skipped)}")
    if failed:
        print(f"\nbenchmarks that crashed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

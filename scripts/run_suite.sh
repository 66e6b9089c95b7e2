#!/usr/bin/env bash
# The whole suite as `make test` runs it, in about the time of its longest part. The network-namespace tests
# (tests/e2e: real-time flights over a shaped 57.6 kbit/s link, little CPU) run beside the rest at a higher CPU
# priority than the rest, so that however busy the rest keeps the machine the real-time radio keeps its share (a
# starved history query over that link once timed out): 5 nice steps, each e2e process three times the rest's weight.
# As root (CI) the e2e tests are raised (nice -5) and the rest keeps the priority it was given; otherwise the rest
# is lowered (nice 5). Lowered, the rest also yields to every other job on the machine: with one core kept busy
# by another job it took 14.5 minutes that way, 9 with the e2e tests raised instead (CONTRIBUTING.md).
# Usage: scripts/run_suite.sh VENV WORKERS
set -uo pipefail
venv=$1
workers=$2
e2e_tmp=$(mktemp -d -t rssiloc-e2e.XXXXXX)
e2e_log="$e2e_tmp.log"
# nice runs its command even where it may not raise the priority: ask the raised process its niceness
if [ "$(nice -n -5 nice 2>/dev/null)" -lt "$(nice)" ]; then e2e_nice=-5 rest_nice=0; else e2e_nice=0 rest_nice=5; fi
nice -n "$e2e_nice" "$venv/bin/pytest" -q --durations=5 -p no:cacheprovider --basetemp="$e2e_tmp" tests/e2e \
    >"$e2e_log" 2>&1 &
e2e_pid=$!
trap 'kill "$e2e_pid" 2>/dev/null' EXIT INT TERM
nice -n "$rest_nice" "$venv/bin/pytest" -q -n "$workers" --dist loadgroup --durations=10 --ignore=tests/e2e
rest_rc=$?
wait "$e2e_pid"
e2e_rc=$?
trap - EXIT INT TERM
echo "---- tests/e2e, run beside the rest (exit $e2e_rc) ----"
cat "$e2e_log"
rm -rf "$e2e_tmp" "$e2e_log"
echo "suite: the rest exit $rest_rc, tests/e2e exit $e2e_rc"
[ "$rest_rc" -eq 0 ] && [ "$e2e_rc" -eq 0 ]

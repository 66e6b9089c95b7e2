#!/usr/bin/env bash
# The whole suite as `make test` runs it, in about the time of its longest part. The network-namespace tests
# (tests/e2e: real-time flights over a shaped 57.6 kbit/s link, little CPU) run beside the rest, and the rest runs
# at a lower CPU priority, so that however busy it keeps the machine the real-time radio keeps its share (a starved
# history query over that link once timed out). nice 5, not more: each e2e process keeps three times the weight,
# and a job elsewhere on the machine does not starve the rest. Usage: scripts/run_suite.sh VENV WORKERS
set -uo pipefail
venv=$1
workers=$2
e2e_tmp=$(mktemp -d -t rssiloc-e2e.XXXXXX)
e2e_log="$e2e_tmp.log"
"$venv/bin/pytest" -q --durations=5 -p no:cacheprovider --basetemp="$e2e_tmp" tests/e2e >"$e2e_log" 2>&1 &
e2e_pid=$!
trap 'kill "$e2e_pid" 2>/dev/null' EXIT INT TERM
nice -n 5 "$venv/bin/pytest" -q -n "$workers" --dist loadgroup --durations=10 --ignore=tests/e2e
rest_rc=$?
wait "$e2e_pid"
e2e_rc=$?
trap - EXIT INT TERM
echo "---- tests/e2e, run beside the rest (exit $e2e_rc) ----"
cat "$e2e_log"
rm -rf "$e2e_tmp" "$e2e_log"
echo "suite: the rest exit $rest_rc, tests/e2e exit $e2e_rc"
[ "$rest_rc" -eq 0 ] && [ "$e2e_rc" -eq 0 ]

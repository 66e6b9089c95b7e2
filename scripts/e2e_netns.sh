#!/usr/bin/env bash
# Two-host end-to-end tests: network namespaces uav/gcs joined by a veth shaped to 57600 bit/s (tests/e2e/).
# Needs root (CAP_NET_ADMIN) and iproute2; installs iproute2 when it is missing (Debian/Ubuntu), then runs the tests.
# Usage: sudo scripts/e2e_netns.sh [pytest args...]
set -euo pipefail
cd "$(dirname "$0")/.."

if [ "$(id -u)" -ne 0 ]; then
    echo "e2e-netns needs root (ip netns, veth, tc); run: sudo make e2e-netns" >&2
    exit 1
fi
scripts/ensure_net_tools.sh
# the tbf qdisc is the only shaping these tests use (netem is not available on every kernel)
exec .venv/bin/pytest -q tests/e2e "$@"

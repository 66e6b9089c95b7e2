#!/usr/bin/env bash
# The two-host tests (tests/e2e) need iproute2 (ip, tc) and openssl; the unit files' test systemd-analyze. Install whichever is missing when we are root
# (Debian/Ubuntu); otherwise say what is missing and let the tests fail loudly rather than skip.
set -euo pipefail
missing=()
command -v ip >/dev/null 2>&1 && command -v tc >/dev/null 2>&1 || missing+=(iproute2)
command -v openssl >/dev/null 2>&1 || missing+=(openssl)
command -v systemd-analyze >/dev/null 2>&1 || missing+=(systemd)  # tests/contract/test_systemd_units.py
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
    apt-get update -qq && apt-get install -y -qq "${missing[@]}"
else
    echo "tests/e2e need: ${missing[*]} (install them, or run as root so this script can)" >&2
fi

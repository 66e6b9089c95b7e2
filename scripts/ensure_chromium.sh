#!/usr/bin/env bash
# The browser tests (tests/integration/test_report_page.py: `rssiloc report`'s page; test_view_page.py:
# `rssiloc view`'s live map) render in headless Chromium (tests/support/chromium.py). Install Debian's chromium when no Chromium is on PATH and we are root (CI: a clean Debian/Ubuntu
# machine); otherwise say what is missing and let the test fail loudly rather than skip. RSSILOC_CHROMIUM names
# another binary.
set -euo pipefail
if [ -n "${RSSILOC_CHROMIUM:-}" ] && command -v "$RSSILOC_CHROMIUM" >/dev/null 2>&1; then exit 0; fi
for b in chromium chromium-browser google-chrome; do
    command -v "$b" >/dev/null 2>&1 && exit 0
done
if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
else
    echo "the browser tests need chromium (apt-get install chromium, or run as root so" \
         "this script can; RSSILOC_CHROMIUM=/path/to/chrome for another build)" >&2
fi

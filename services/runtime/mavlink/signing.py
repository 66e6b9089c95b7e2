"""MAVLink 2 signing of what the sensor sends, with the key file ingest reads (`--signing-key`): with ingest's
`--signing-key`, an unsigned RSSI_SCAN is rejected, so the sensor signs with the same secret.

The key file convention is the shared one (services/runtime/mavlink/signing_key.py, also what ingest reads): exactly 32
bytes is the raw secret, 64 hex digits that secret in hex, anything else a passphrase whose SHA-256 is the secret
(MAVProxy's `signing setup`). The signature's timestamp (10 us units since 2015-01-01) follows the host clock and
never goes back, so ingest's replay check accepts every frame once.
"""

from __future__ import annotations

import time
from typing import Any

from rssiloc.services.runtime.mavlink.signing_key import KEY_LEN, load_key

EPOCH_2015_S = 1_420_070_400
LINK_ID = 191 & 0xFF  # one signing stream per (link id, system, component): ours, whatever the autopilot uses


def enable(enc: Any, secret: bytes) -> None:
    """Make MAVLink encoder `enc` sign every frame it packs."""
    enc.signing.secret_key = secret
    enc.signing.link_id = LINK_ID
    enc.signing.sign_outgoing = True
    enc.signing.timestamp = now_10us()


def now_10us() -> int:
    return int((time.time() - EPOCH_2015_S) * 100_000)


def refresh(enc: Any) -> None:
    """Before a frame: the timestamp catches up with the clock (pymavlink only adds 1 per frame)."""
    if enc.signing.sign_outgoing:
        enc.signing.timestamp = max(enc.signing.timestamp, now_10us())

__all__ = ["KEY_LEN", "load_key"]

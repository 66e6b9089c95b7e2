"""The MAVLink 2 signing key file, one convention for every service that signs or checks frames (ingest, sensor),
and for the command key the planner signs GuidanceCommands with and ingest checks them by (command_auth.py).

A file of exactly 32 bytes is the raw secret; a file holding 64 hex digits (with optional whitespace) is that
secret in hex; anything else is a passphrase, and the secret is the SHA-256 of its text without surrounding
whitespace (the convention of MAVProxy's `signing setup`).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

KEY_LEN = 32


def load_key(path: str | Path) -> bytes:
    """The 32-byte secret of the key file `path`; ValueError for an empty one, OSError for one it cannot read."""
    raw = Path(path).read_bytes()
    if len(raw) == KEY_LEN:
        return raw
    text = raw.strip()
    if len(text) == 2 * KEY_LEN:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if not text:
        raise ValueError(f"signing key file {path} is empty")
    return hashlib.sha256(text).digest()

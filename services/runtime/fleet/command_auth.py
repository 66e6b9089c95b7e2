"""Who may command: GuidanceCommand's `auth`, an HMAC-SHA256 tag under a key that the planner and ingest share
(`--command-key FILE` on both; the key-file convention of signing_key.py: 32 raw bytes, 64 hex digits, or a
passphrase hashed with SHA-256).

The tag covers the command's canonical encoding: DOMAIN followed by the message's JSON (schemas.validation.encode,
msgspec's: fields in their declared order, every field written, floats in their shortest round-trip form) with
`auth` null, so every field -- target, altitude, speed, sequence, source, source time -- is authenticated, and a
tag made for another message type or scheme never verifies. Both ends must run the same schema (a field added later
changes the encoding: both are upgraded together). A stray or hostile session on the bus, or a second planner with
another key (or none), cannot make a tag; a replayed one is refused by ingest's sequence and age window (gate.py,
commands.py).
"""

from __future__ import annotations

import hashlib
import hmac
from pathlib import Path

import msgspec

from rssiloc.schemas.messages import GuidanceCommand
from rssiloc.schemas.validation import encode
from rssiloc.services.runtime.mavlink.signing_key import load_key

DOMAIN = b"rssiloc GuidanceCommand HMAC-SHA256 v1\n"


def canonical(cmd: GuidanceCommand) -> bytes:
    """The bytes the tag covers: DOMAIN + the command's JSON with auth null."""
    return DOMAIN + encode(msgspec.structs.replace(cmd, auth=None))


def tag(cmd: GuidanceCommand, key: bytes) -> str:
    """The HMAC-SHA256 tag of `cmd` under `key`, 64 lowercase hex digits."""
    return hmac.new(key, canonical(cmd), hashlib.sha256).hexdigest()


def sign(cmd: GuidanceCommand, key: bytes) -> GuidanceCommand:
    """`cmd` with its tag."""
    return msgspec.structs.replace(cmd, auth=tag(cmd, key))


def verify(cmd: GuidanceCommand, key: bytes) -> bool:
    """Whether `cmd` carries the tag `key` makes of it (compared in constant time)."""
    return cmd.auth is not None and hmac.compare_digest(cmd.auth, tag(cmd, key))


def load_command_key(path: Path | None) -> bytes | None:
    """The shared command key of `--command-key FILE` (runtime/mavlink/signing_key.py's file convention), None without
    one; ValueError with one line for a file that is not a key."""
    if path is None:
        return None
    try:
        return load_key(path)
    except (OSError, ValueError) as exc:
        raise ValueError(f"--command-key {path}: {getattr(exc, 'strerror', None) or exc}") from None

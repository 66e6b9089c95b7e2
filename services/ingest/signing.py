"""MAVLink 2 message signing: the secret key file, and the check of an incoming signed frame.

The signature is the first 6 bytes of SHA-256(secret_key + frame without its last 6 bytes); the 6-byte timestamp
(10 us units since 2015-01-01) must grow on each (link id, system, component) stream, which stops replays.
pymavlink's own check records a stream's timestamp before it verifies the signature, so a single forged frame with
a far-future timestamp would make every later genuine frame look like a replay; here the timestamp is recorded only
after the signature is verified.
"""

from __future__ import annotations

import hashlib
import hmac

from rssiloc.services.runtime.mavlink.signing_key import KEY_LEN

NEW_STREAM_SLACK = 60 * 100_000  # a new stream may start up to 1 min behind the newest timestamp seen (10 us units)


class SignatureChecker:
    """Verifies signed MAVLink 2 frames against one secret key."""

    def __init__(self, secret: bytes) -> None:
        if len(secret) != KEY_LEN:
            raise ValueError(f"a MAVLink signing key has {KEY_LEN} bytes, not {len(secret)}")
        self._secret = secret
        self._streams: dict[tuple[int, int, int], int] = {}
        self._newest = 0

    def check(self, frame: bytes, sysid: int, compid: int) -> str | None:
        """None when `frame` (a whole signed frame, bytes) is genuine and fresh, else the rejection reason:
        `bad_signature` or `replayed`."""
        if len(frame) < 13:
            return "bad_signature"
        digest = hashlib.sha256(self._secret + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(digest, frame[-6:]):
            return "bad_signature"
        link_id = frame[-13]
        timestamp = int.from_bytes(frame[-12:-6], "little")
        stream = (link_id, sysid, compid)
        last = self._streams.get(stream)
        if last is not None:
            if timestamp <= last:
                return "replayed"
        elif timestamp + NEW_STREAM_SLACK < self._newest:
            return "replayed"
        self._streams[stream] = timestamp
        self._newest = max(self._newest, timestamp)
        return None

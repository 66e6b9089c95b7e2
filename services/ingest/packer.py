"""Ingest's own MAVLink frames (commands, stream requests, the ground-station report) from one source (system,
component), signed when the link is: a signed autopilot takes signed frames only."""

from __future__ import annotations

import threading
import time
from typing import Any

from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect

SIGNING_EPOCH_S = 1_420_070_400  # MAVLink signing timestamps: 10 us units since 2015-01-01 00:00 UTC
GCS_SYSID, GCS_COMPID = 255, 190  # the ids a ground station uses (MAV_COMP_ID_MISSIONPLANNER)


def gcs_heartbeat() -> bytes:
    """A ground station's HEARTBEAT frame (GCS_SYSID:GCS_COMPID, unsigned): what udpout: sends so that the remote
    learns where to send."""
    mod = mavlink_dialect.load()
    mav = mod.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
    return bytes(mav.heartbeat_encode(mod.MAV_TYPE_GCS, mod.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav))


class Packer:
    """Encodes and packs frames; thread-safe (the sequence number and the signing timestamp are one state)."""

    def __init__(self, source_ids: tuple[int, int], signing_key: bytes | None = None) -> None:
        self.mod = mavlink_dialect.load()
        self.mav = self.mod.MAVLink(None, srcSystem=source_ids[0], srcComponent=source_ids[1])
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 0
        self._lock = threading.Lock()

    def pack(self, msg: Any) -> bytes:
        """One frame of `msg` (a dialect message object)."""
        with self._lock:
            mav = self.mav
            if mav.signing.sign_outgoing:  # the signing timestamp follows the wall clock, and only ever grows
                mav.signing.timestamp = max(mav.signing.timestamp + 1,
                                            int((time.time() - SIGNING_EPOCH_S) * 100_000))
            frame = bytes(msg.pack(mav))
            mav.seq = (mav.seq + 1) % 256
            return frame

    def encode(self, name: str, fields: dict[str, Any]) -> bytes:
        """One frame of message `name` (e.g. "STATUSTEXT") with `fields`."""
        return self.pack(getattr(self.mav, f"{name.lower()}_encode")(**fields))

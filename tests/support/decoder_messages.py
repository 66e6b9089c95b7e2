"""Decoded MAVLink messages for ingest's decoder tests (RSSI_SCAN, GLOBAL_POSITION_INT and SYSTEM_TIME as the
fields pymavlink gives), a decoder with counters, and the samples out of its outputs."""

from __future__ import annotations

import logging
from types import SimpleNamespace

from rssiloc.schemas.messages import RssiSample
from rssiloc.services.ingest.decoder import Decoder
from rssiloc.services.runtime.bus.counters import Counters

NO = 32767
NOPOS = 2147483647
T0_US = 1_700_000_000_000_000
BOOT_OFFSET_US = T0_US - 100_000 * 1000  # UNIX us at boot: boot time 100 s is T0


def make(**kw: object) -> tuple[Decoder, Counters]:
    counters = Counters(logging.getLogger("test"))
    return Decoder(counters, **kw), counters  # type: ignore[arg-type]


def scan(t_us: int, lat: int = 473_977_000, lon: int = 85_455_000, rssi: list | None = None,
         alt: int = 500_000, rel: int = 100_000) -> SimpleNamespace:
    rssi = rssi if rssi is not None else [-6543, -12000, NO, NO, NO, NO, NO, NO]
    return SimpleNamespace(time_usec=t_us, lat=lat, lon=lon, alt=alt, relative_alt=rel, rssi=rssi)


def gpi(boot_ms: int, lat: int = 473_977_000, lon: int = 85_455_000, alt: int = 500_000, rel: int = 100_000,
        hdg: int = 9000) -> SimpleNamespace:
    return SimpleNamespace(time_boot_ms=boot_ms, lat=lat, lon=lon, alt=alt, relative_alt=rel,
                           vx=123, vy=-45, vz=6, hdg=hdg)


def systime(boot_ms: int, unix_us: int | None = None) -> SimpleNamespace:
    return SimpleNamespace(time_boot_ms=boot_ms,
                           time_unix_usec=BOOT_OFFSET_US + boot_ms * 1000 if unix_us is None else unix_us)


def samples(outs: list) -> list[RssiSample]:
    return [m for _, m in outs if isinstance(m, RssiSample)]

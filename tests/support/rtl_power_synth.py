"""Synthetic rtl_power logs along a real flight track: a 433.92 MHz transmitter at a local position, readings with
seeded 4 dB shadowing, stamped once a second on a receiver clock that is `offset_s` behind the track's, in rtl_power's
local-time format. For the tests of `rssiloc join` and of the sensor's own log."""

from __future__ import annotations

from datetime import datetime, tzinfo
from pathlib import Path

import numpy as np

from rssiloc.services.offline.tracks import load_track
from rssiloc.services.runtime.geo.frame import LocalFrame
from tests.harness import REPO

BIN = REPO / "tests" / "data" / "sitl_copter_lawnmower.bin"  # a DataFlash log flown on ArduCopter SITL
TX_LOCAL_M = (120.0, -60.0)  # the transmitter, m east and north of the track's centre
CHANNEL = "0=433.92M:20k"  # the band the transmitter's two bins fall in


def rtl_power_log(path: Path, offset_s: float, tz: tzinfo) -> tuple[float, float]:
    """Write rtl_power's lines for the transmitter along BIN's track, one per second of the receiver's clock
    (offset_s behind the track's, stamps in `tz`); returns the transmitter's (lat, lon)."""
    track = load_track(BIN)
    frame = LocalFrame.centred_on(track.lat, track.lon)
    rng = np.random.default_rng(7)
    lines = []
    for t_dev in np.arange(track.t_s[0] - offset_s + 5.0, track.t_s[-1] - offset_s - 5.0, 1.0):
        t = t_dev + offset_s
        x, y = frame.to_local(np.interp(t, track.t_s, track.lat), np.interp(t, track.t_s, track.lon))
        d = float(np.sqrt((x - TX_LOCAL_M[0]) ** 2 + (y - TX_LOCAL_M[1]) ** 2 +
                          np.interp(t, track.t_s, track.rel_alt_m) ** 2))
        level = -10.0 - 25.0 * np.log10(d) + rng.normal(0.0, 4.0)
        stamp = datetime.fromtimestamp(float(np.floor(t_dev)), tz).strftime("%Y-%m-%d, %H:%M:%S")
        noise = rng.normal(-85.0, 1.0, 4)
        bins = [noise[0], level, level, noise[3]]  # the band's two 10 kHz bins carry the carrier
        lines.append(f"{stamp}, 433900000, 433940000, 10000.00, 4096, " + ", ".join(f"{v:.2f}" for v in bins))
    path.write_text("\n".join(lines) + "\n")
    lat, lon = frame.to_geodetic(np.array([TX_LOCAL_M[0]]), np.array([TX_LOCAL_M[1]]))
    return float(lat[0]), float(lon[0])

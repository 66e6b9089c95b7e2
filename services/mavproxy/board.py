"""The estimates a ground station has heard, per (sender, channel), and the console line for each change. Pure."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from rssiloc.services.runtime.geo.frame import haversine_m
from rssiloc.services.runtime.mavlink.gcs_wire import marker_channel, parse_status_text

SAME_PLACE_M = 1.0  # a marker this close to the line's position is the same estimate again: not a change


@dataclass(frozen=True)
class Heard:
    """One transmitter's newest estimate: sender sysid, channel, position (deg), 95% radius (m) or None, t_s when
    heard (MAVProxy's packet time, s), updates heard so far."""

    sysid: int
    channel: int
    lat: float
    lon: float
    radius95_m: float | None
    t_s: float
    updates: int = 1


@dataclass(frozen=True)
class Update:
    """A change worth a console line and a redraw: the estimate now, and how far it moved (m; None: new)."""

    heard: Heard
    moved_m: float | None

    def line(self) -> str:
        h = self.heard
        r95 = f" r95 {h.radius95_m:.0f} m" if h.radius95_m is not None else ""
        how = "new" if self.moved_m is None else f"moved {self.moved_m:.0f} m"
        return f"rssiloc ch{h.channel} (sysid {h.sysid}): {h.lat:.6f},{h.lon:.6f}{r95} ({how})"


@dataclass
class EstimateBoard:
    """Every estimate heard on the link, newest per (sysid, channel)."""

    heard: dict[tuple[int, int], Heard] = field(default_factory=dict)

    def on_statustext(self, sysid: int, text: str, t_s: float) -> Update | None:
        """A STATUSTEXT: an Update when it is rssiloc's line, None for any other text."""
        line = parse_status_text(text)
        if line is None:
            return None
        return self._put(Heard(sysid, line.channel, line.lat, line.lon, line.radius95_m, t_s))

    def on_marker(self, sysid: int, icao_address: int, lat_e7: int, lon_e7: int, t_s: float) -> Update | None:
        """An ADSB_VEHICLE: an Update when it is rssiloc's marker at a new place (the line before it, when one came,
        carried the same estimate and its radius, which the marker keeps), None otherwise."""
        channel = marker_channel(icao_address)
        if channel is None:
            return None
        lat, lon = lat_e7 * 1e-7, lon_e7 * 1e-7
        if not (abs(lat) <= 90.0 and abs(lon) <= 180.0):
            return None
        old = self.heard.get((sysid, channel))
        return self._put(Heard(sysid, channel, lat, lon, None if old is None else old.radius95_m, t_s))

    def _put(self, new: Heard) -> Update | None:
        """Keep `new`; an Update unless it is the estimate already held (same place and radius: the line and the
        marker of one estimate, or an estimate that did not move)."""
        key = (new.sysid, new.channel)
        old = self.heard.get(key)
        if old is not None:
            new = replace(new, updates=old.updates + 1)
        self.heard[key] = new
        if old is None:
            return Update(new, None)
        moved = float(haversine_m(old.lat, old.lon, new.lat, new.lon))
        return None if moved < SAME_PLACE_M and new.radius95_m == old.radius95_m else Update(new, moved)

    def rows(self, now_s: float) -> list[str]:
        """The `rssiloc` command's table: one line per transmitter, channel order."""
        if not self.heard:
            return ["rssiloc: no estimate heard yet"]
        out = []
        for (_sysid, _ch), h in sorted(self.heard.items()):
            r95 = f"{h.radius95_m:.0f} m" if h.radius95_m is not None else "-"
            out.append(f"rssiloc ch{h.channel} sysid {h.sysid}: {h.lat:.6f},{h.lon:.6f} r95 {r95}, "
                       f"{h.updates} updates, {max(0.0, now_s - h.t_s):.0f} s ago")
        return out

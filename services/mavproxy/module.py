"""The MAVProxy module (MAVProxy.modules.lib.mp_module): EstimateBoard fed from the link, a console line per change,
a 95% circle and a label per transmitter on every map module, and the `rssiloc [list|clear]` command."""

from __future__ import annotations

import time
from typing import Any

from MAVProxy.modules.lib import mp_module
from MAVProxy.modules.mavproxy_map import mp_slipmap_util as slip  # the map's objects: no GUI needed to make them

from rssiloc.services.mavproxy.board import EstimateBoard, Heard

LAYER = "rssiloc"
COLOUR = (255, 0, 255)  # magenta: apart from the fence (green), the mission (white) and ADS-B traffic
LINE_WIDTH = 2


def map_objects(h: Heard) -> list[Any]:
    """The map's objects for one estimate: its 95% circle (when the radius is known) and a label at the point."""
    key = f"rssiloc:{h.sysid}:{h.channel}"
    r95 = f" r95 {h.radius95_m:.0f}m" if h.radius95_m is not None else ""
    objs: list[Any] = [slip.SlipLabel(f"{key}:label", (h.lat, h.lon), f"RSSI{h.channel}{r95}", LAYER, COLOUR)]
    if h.radius95_m is not None and h.radius95_m > 0:
        objs.append(slip.SlipCircle(f"{key}:circle", LAYER, (h.lat, h.lon), h.radius95_m, COLOUR, LINE_WIDTH))
    return objs


class RssilocModule(mp_module.MPModule):
    """rssiloc's estimates in MAVProxy. multi_vehicle: ingest sends as its own system (255), not the autopilot."""

    def __init__(self, mpstate: Any) -> None:
        super().__init__(mpstate, "rssiloc", "rssiloc transmitter estimates", public=True, multi_vehicle=True)
        self.board = EstimateBoard()
        self.drawn_on: set[int] = set()  # id() of the map modules that hold every estimate
        self.add_command("rssiloc", self.cmd_rssiloc, "rssiloc transmitter estimates", ["<list|clear>"])

    def mavlink_packet(self, m: Any) -> None:
        t_s = float(getattr(m, "_timestamp", None) or time.time())
        kind = m.get_type()
        if kind == "STATUSTEXT":
            up = self.board.on_statustext(m.get_srcSystem(), str(m.text), t_s)
        elif kind == "ADSB_VEHICLE":
            up = self.board.on_marker(m.get_srcSystem(), int(m.ICAO_address), int(m.lat), int(m.lon), t_s)
        else:
            return
        if up is not None:
            print(up.line())
            for mp in self.maps():
                self.draw(mp, up.heard)

    def maps(self) -> list[Any]:
        """The map modules loaded now (the map itself, and any other public module named map*)."""
        return [mp for mp in self.module_matching("map*") if getattr(mp, "map", None) is not None]

    def draw(self, mp: Any, h: Heard) -> None:
        for obj in map_objects(h):
            mp.map.add_object(obj)

    def idle_task(self) -> None:
        """A map loaded after estimates arrived gets them all."""
        for mp in self.maps():
            if id(mp) not in self.drawn_on:
                self.drawn_on.add(id(mp))
                for h in self.board.heard.values():
                    self.draw(mp, h)

    def cmd_rssiloc(self, args: list[str]) -> None:
        if not args or args[0] == "list":
            for row in self.board.rows(time.time()):
                print(row)
        elif args[0] == "clear":
            for h in self.board.heard.values():
                for mp in self.maps():
                    for obj in map_objects(h):
                        mp.map.remove_object(obj.key)
            self.board.heard.clear()
            print("rssiloc: cleared")
        else:
            print("usage: rssiloc <list|clear>")

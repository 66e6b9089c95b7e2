"""A MAVProxy module standing in for the map's window (wxPython cannot open one on a headless machine): public,
named like a map module, with a `map` whose add_object / remove_object print what a real slipmap would be given.
Loaded in a real MAVProxy by tests/integration/test_mavproxy_module.py (`--load-module tests.support...`)."""

from __future__ import annotations

from typing import Any

from MAVProxy.modules.lib import mp_module


class _PrintingMap:
    def add_object(self, obj: Any) -> None:
        radius = getattr(obj, "radius", None)
        where = getattr(obj, "latlon", None) or getattr(obj, "point", None)
        print(f"mapprobe add {type(obj).__name__} {obj.key} layer={obj.layer} at={where} radius={radius}")

    def remove_object(self, key: str) -> None:
        print(f"mapprobe remove {key}")


class MapProbe(mp_module.MPModule):
    def __init__(self, mpstate: Any) -> None:
        super().__init__(mpstate, "mapprobe", "a map that prints", public=True)
        self.map = _PrintingMap()


def init(mpstate: Any) -> MapProbe:
    return MapProbe(mpstate)

"""The browser map of `rssiloc view` in headless Chromium, for the tests: `get(port, path)` over HTTP, `render(...)`
what the page says it drew (window.rssilocMap: CSS px) and its screenshot, `near(...)` pixels of a colour, and
`assert_track_and_region(...)`: the track's colour on the track's points and a 95% region's edge and fill where the
page drew them."""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np

from rssiloc.services.runtime.bus.processes import Proc
from rssiloc.services.runtime.foxglove.fix import color_hex
from tests.harness import wait_until
from tests.support.chromium import DevTools, screenshot

WIDTH, HEIGHT = 1200, 800
BACKGROUND = (0xF4, 0xF4, 0xF0)  # the page's, without a basemap
TRACK_HEX = "#1f77b4"


def get(port: int, path: str) -> tuple[int, str, bytes]:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}{path}", timeout=10) as res:
            return res.status, res.headers.get("Content-Type", ""), res.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.headers.get("Content-Type", ""), exc.read()


def near(pixels: np.ndarray, hex_colour: str, tol: int) -> np.ndarray:
    rgb = np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])
    return np.abs(pixels - rgb).max(axis=-1) <= tol


def drawn_state(tools: DevTools, session: str) -> dict[str, Any]:
    expr = ("JSON.stringify({map: window.rssilocMap, panel: document.getElementById('panel').getBoundingClientRect(),"
            " text: document.getElementById('panel').textContent})")
    value: str = tools.call("Runtime.evaluate", {"expression": expr, "returnByValue": True}, session)["result"]["value"]
    doc: dict[str, Any] = json.loads(value)
    return doc


def render(port: int, view: Proc, tmp_path: Path, tiles: bool = False) -> tuple[dict[str, Any], np.ndarray]:
    """What the page says it drew and its screenshot (1200 x 800 px, saved in tmp_path), once it has drawn the
    view's current state (and every basemap tile in view, with `tiles`)."""
    seq = json.loads(get(port, "/state.json")[2])["seq"]
    tools = DevTools(tmp_path / "profile")
    try:
        session = tools.open_page(f"http://127.0.0.1:{port}/", 1200, 800)
        got: dict[str, Any] = {}

        def drawn() -> bool:  # the page polls state.json itself: wait until it has drawn this state
            got.update(drawn_state(tools, session))
            m = got["map"]
            return bool(m["seq"] == seq and (not tiles or (m["tiles"] and m["tiles"]["drawn"] == m["tiles"]["wanted"])))

        wait_until(drawn, 30, lambda: f"the page did not draw state {seq}: {got}", watch=[view], poll_s=0.1)
        png = tmp_path / "view_map.png"
        page = screenshot(tools, session, [0, 0, 1200, 800], png)
        print(f"screenshot: {png}")
    finally:
        tools.close()
    return got, page


def assert_track_and_region(got: dict[str, Any], page: np.ndarray, min_track_points: int,
                            method: str = "ml") -> None:
    """The page is drawn: the track's colour at >= 90% of its visible points (at least `min_track_points` of them),
    and some region of `method` in view, larger than 20 px, shows its edge colour and its translucent fill."""
    assert got["map"]["error"] is None, got["map"]["error"]
    assert len(np.unique(page.reshape(-1, 3), axis=0)) > 50, "a blank page"
    panel = got["panel"]

    def visible(x: float, y: float) -> bool:
        under_panel = panel["left"] <= x <= panel["right"] and panel["top"] <= y <= panel["bottom"]
        return 6 <= x < WIDTH - 6 and 6 <= y < HEIGHT - 6 and not under_panel

    track = [(x, y) for x, y in got["map"]["track"] if visible(x, y)]
    assert len(track) >= min_track_points, (len(track), got["map"]["track"][:5], panel)
    blue = [near(page[round(y) - 3:round(y) + 4, round(x) - 3:round(x) + 4], TRACK_HEX, 60).any() for x, y in track]
    assert np.mean(blue) >= 0.9, blue  # the track's colour at its points (markers drawn on top hide a few)
    colour = color_hex(method)
    rgb = np.array([int(colour[i:i + 2], 16) for i in (1, 3, 5)])
    fill = np.round(0.85 * np.array(BACKGROUND) + 0.15 * rgb).astype(int)  # the page's alpha 0.15 over its background
    seen = []
    for region in got["map"]["regions"]:
        x0, y0, x1, y1 = (round(v) for v in region["box"])
        if region["method"] != method or x1 - x0 <= 20 or y1 - y0 <= 20 or not (visible(x0, y0) and visible(x1, y1)):
            continue
        inside = page[y0:y1 + 1, x0:x1 + 1]
        edge = int(near(inside, colour, 60).sum())
        filled = float((np.abs(inside - fill).max(axis=-1) <= 12).mean())
        seen.append((region["channel"], edge, filled))
        if edge > 40 and filled > 0.2:
            return
    raise AssertionError(f"no {method} region drawn in view: (channel, edge px, fill share) {seen}; "
                         f"regions {got['map']['regions']}")

"""Lines of latitude and longitude over a map drawn in a local metric frame, with their labels.

The map is in local metres (a transverse Mercator centred on the data), where parallels and meridians are curves,
not the axes' grid: each line is sampled along the view and projected, so a label is exactly where its line is. A
step from 1, 2, 5 x 10^k degrees gives at most MAX_LINES lines across the view on each axis. Longitudes are
unwrapped about the view's centre, so a view across the antimeridian is labelled 179.99°E, 180°, 179.99°W.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rssiloc.services.runtime.geo.frame import LocalFrame

Array = npt.NDArray[np.float64]
MAX_LINES = 6
STEPS_DEG = tuple(m * 10.0**e for e in range(1, -7, -1) for m in (5, 2, 1))  # 50, 20, 10, 5, ..., 1e-6
SAMPLES = 64  # points per line


@dataclass(frozen=True)
class GraticuleLine:
    """kind 'lat' (a parallel) or 'lon' (a meridian); value_deg its latitude or longitude (lon in (-180, 180]);
    x, y (SAMPLES,) its points in the frame, metres."""

    kind: str
    value_deg: float
    label: str
    x: Array
    y: Array


def _step(span_deg: float) -> float:
    for step in reversed(STEPS_DEG):  # the finest step that keeps the lines few
        if span_deg / step <= MAX_LINES:
            return step
    return STEPS_DEG[0]


def _decimals(step: float) -> int:
    return max(0, math.ceil(-math.log10(step) - 1e-9))


def format_lat(value: float, decimals: int) -> str:
    text = f"{abs(value):.{decimals}f}"
    return f"{text}°" if float(text) == 0 else f"{text}°{'N' if value > 0 else 'S'}"


def format_lon(value: float, decimals: int) -> str:
    lon = (value + 180.0) % 360.0 - 180.0
    if lon == -180.0:
        lon = 180.0
    text = f"{abs(lon):.{decimals}f}"
    if float(text) in (0.0, 180.0):
        return f"{text}°"
    return f"{text}°{'E' if lon > 0 else 'W'}"


def graticule(frame: LocalFrame, xlim: tuple[float, float], ylim: tuple[float, float]) -> list[GraticuleLine]:
    """Parallels and meridians crossing the view xlim x ylim (metres in `frame`)."""
    gx, gy = np.meshgrid(np.linspace(*xlim, 17), np.linspace(*ylim, 17))
    lat, lon = frame.to_geodetic(gx.ravel(), gy.ravel())
    ref = frame.lon0
    lon = ref + ((lon - ref + 180.0) % 360.0 - 180.0)  # unwrapped about the frame's centre
    lines: list[GraticuleLine] = []
    lat_lo, lat_hi, lon_lo, lon_hi = float(lat.min()), float(lat.max()), float(lon.min()), float(lon.max())
    lat_step, lon_step = _step(lat_hi - lat_lo), _step(lon_hi - lon_lo)
    pad_lon, pad_lat = 0.5 * (lon_hi - lon_lo), 0.5 * (lat_hi - lat_lo)  # the view's corners bulge: overshoot
    along_lon = np.linspace(lon_lo - pad_lon, lon_hi + pad_lon, SAMPLES)
    along_lat = np.clip(np.linspace(lat_lo - pad_lat, lat_hi + pad_lat, SAMPLES), -90.0, 90.0)
    dec = _decimals(lat_step)
    for k in range(math.ceil(lat_lo / lat_step), math.floor(lat_hi / lat_step) + 1):
        value = round(k * lat_step, dec + 3)
        x, y = frame.to_local(np.full(SAMPLES, value), along_lon)
        lines.append(GraticuleLine("lat", value, format_lat(value, dec), x, y))
    dec = _decimals(lon_step)
    for k in range(math.ceil(lon_lo / lon_step), math.floor(lon_hi / lon_step) + 1):
        value = round(k * lon_step, dec + 3)
        x, y = frame.to_local(along_lat, np.full(SAMPLES, value))
        norm = (value + 180.0) % 360.0 - 180.0
        lines.append(GraticuleLine("lon", 180.0 if norm == -180.0 else norm, format_lon(value, dec), x, y))
    return lines


def edge_ticks(lines: list[GraticuleLine], xlim: tuple[float, float], ylim: tuple[float, float],
               kind: str) -> list[tuple[float, str]]:
    """Tick positions and labels for the map's edges: a parallel ('lat') where it meets the right edge (a y, metres),
    a meridian ('lon') where it meets the top edge (an x); lines that leave the view before the edge get none."""
    out = []
    for line in lines:
        if line.kind != kind:
            continue
        along, across, at, span = (line.x, line.y, xlim[1], ylim) if kind == "lat" else (line.y, line.x, ylim[1], xlim)
        order = np.argsort(along)
        if not along[order[0]] <= at <= along[order[-1]]:
            continue
        pos = float(np.interp(at, along[order], across[order]))
        if span[0] <= pos <= span[1]:
            out.append((pos, line.label))
    return out

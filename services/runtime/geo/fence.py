"""The geofence: a GeoJSON polygon (RFC 7946, positions [lon, lat]) whose holes are no-go zones, and closed-form
containment of points, straight paths and loiter circles in a local metric frame.

Entry: `load_fence(path)` -> `Fence`. Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from rssiloc.services.runtime.geo import fence_formats
from rssiloc.services.runtime.geo.frame import LocalFrame, circular_mean_deg

Array = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

MAX_FILE_BYTES = 10 * 1024 * 1024  # a fence is a few corners; a bigger file is the wrong file
MAX_VERTICES = 2000  # every ring together: the crossing check is O(E^2) pairs, 4M at most
MAX_EXTENT_M = 50_000.0  # a flight area, and far inside the local frame's sub-metre range
MIN_AREA_M2 = 1.0
NO_GO = "no-go"


class FenceError(ValueError):
    """A fence file that cannot be used, with one line saying why."""


@dataclass(frozen=True)
class Fence:
    """The allowed area: `rings_xy[0]` the fence, the others its no-go zones, each (V, 2) x east, y north metres in
    `frame`, closed (last = first). `ignored` counts features of the file that were not polygons."""

    frame: LocalFrame
    rings_xy: tuple[Array, ...]
    rings_lonlat: tuple[Array, ...]
    ignored: int = 0

    # -- local metric frame (vectorised) ---------------------------------------------------------------------------
    @cached_property  # the rings never change (frozen): one concatenation per fence, not per query
    def edges(self) -> tuple[Array, Array]:
        """Every edge of every ring: starts (E, 2), ends (E, 2), metres."""
        a = np.concatenate([r[:-1] for r in self.rings_xy])
        b = np.concatenate([r[1:] for r in self.rings_xy])
        return a, b

    def points_inside_xy(self, xy: npt.ArrayLike, margin_m: float = 0.0) -> BoolArray:
        """(N, 2) metres -> (N,) inside the fence, outside every hole, at least margin_m from every edge."""
        p = _points(xy)
        a, b = self.edges
        inside = _even_odd(p, a, b)
        if margin_m > 0:
            inside &= self.edge_distance_xy(p) >= margin_m
        return inside

    def edge_distance_xy(self, xy: npt.ArrayLike) -> Array:
        """(N, 2) metres -> (N,) metres to the nearest edge of any ring (inside or out)."""
        a, b = self.edges
        return np.asarray(_point_segment_distance(_points(xy), a, b).min(axis=1))

    def segments_inside_xy(self, start_xy: npt.ArrayLike, end_xy: npt.ArrayLike, margin_m: float = 0.0) -> BoolArray:
        """(N, 2), (N, 2) metres -> (N,) the straight segment from start to end stays inside, margin_m from every
        edge (touching no edge at margin 0)."""
        s, e = _points(start_xy), _points(end_xy)
        a, b = self.edges
        inside = _even_odd(np.concatenate((s, e)), a, b)  # both ends in one pass
        ok = inside[:len(s)] & inside[len(s):]
        if margin_m <= 0:  # touching nothing is meeting no edge: the intersection test alone, a third of the cost
            return np.asarray(ok & ~_segments_intersect(s, e, a, b).any(axis=1))
        dist = _segment_segment_distance(s, e, a, b).min(axis=1)
        return ok & (dist >= margin_m) & (dist > 0.0)

    def circles_inside_xy(self, centre_xy: npt.ArrayLike, radius_m: npt.ArrayLike,
                          margin_m: float = 0.0) -> BoolArray:
        """(N, 2) metres, (N,) or scalar radius m -> (N,) the whole circle (and its disc) stays inside, margin_m
        from every edge."""
        c = _points(centre_xy)
        r = np.broadcast_to(np.asarray(radius_m, dtype=float), (c.shape[0],))
        a, b = self.edges
        dist = _point_segment_distance(c, a, b).min(axis=1)
        return _even_odd(c, a, b) & (dist >= r + margin_m) & (dist > 0.0)

    # -- degrees ---------------------------------------------------------------------------------------------------
    def to_local(self, lat: npt.ArrayLike, lon: npt.ArrayLike) -> Array:
        """(N,) degrees -> (N, 2) x east, y north metres in the fence's frame."""
        x, y = self.frame.to_local(np.atleast_1d(np.asarray(lat, dtype=float)),
                                   np.atleast_1d(np.asarray(lon, dtype=float)))
        return np.stack([x, y], axis=1)

    def contains_point(self, lat: float, lon: float, margin_m: float = 0.0) -> bool:
        return bool(self.points_inside_xy(self.to_local(lat, lon), margin_m)[0])

    def contains_path(self, points: Sequence[tuple[float, float]] | npt.ArrayLike, margin_m: float = 0.0) -> bool:
        """A polyline of (lat, lon) degree pairs, (N, 2), N >= 1: every point and every straight leg between
        consecutive points inside (a single point: that point)."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        if pts.shape[0] == 0 or not np.isfinite(pts).all():
            return False
        xy = self.to_local(pts[:, 0], pts[:, 1])
        if xy.shape[0] == 1:
            return bool(self.points_inside_xy(xy, margin_m)[0])
        return bool(self.segments_inside_xy(xy[:-1], xy[1:], margin_m).all())

    def contains_circle(self, lat: float, lon: float, radius_m: float, margin_m: float = 0.0) -> bool:
        if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(radius_m)):
            return False
        return bool(self.circles_inside_xy(self.to_local(lat, lon), radius_m, margin_m)[0])


# -- geometry --------------------------------------------------------------------------------------------------------
def _points(xy: npt.ArrayLike) -> Array:
    return np.asarray(xy, dtype=float).reshape(-1, 2)


def _even_odd(p: Array, a: Array, b: Array) -> BoolArray:
    """(N, 2) points, (E, 2) edge starts and ends -> (N,) an odd number of edges crosses the ray east of the point."""
    px, py = p[:, 0:1], p[:, 1:2]
    ax, ay, bx, by = a[:, 0], a[:, 1], b[:, 0], b[:, 1]
    straddles = (ay > py) != (by > py)  # (N, E); a horizontal edge never straddles
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = ax + (py - ay) * (bx - ax) / (by - ay)
    crosses = straddles & (px < x_cross)
    return np.asarray(crosses.sum(axis=1) % 2 == 1)


def _point_segment_distance(p: Array, a: Array, b: Array) -> Array:
    """(N, 2) points, (E, 2) segment starts and ends -> (N, E) distances, m."""
    d = b - a  # (E, 2)
    len2 = np.maximum((d * d).sum(axis=1), 1e-300)
    rel = p[:, None, :] - a[None, :, :]  # (N, E, 2)
    t = np.clip((rel * d[None]).sum(axis=2) / len2, 0.0, 1.0)
    closest = a[None] + t[..., None] * d[None]
    return np.asarray(np.linalg.norm(p[:, None, :] - closest, axis=2))


def _cross(o: Array, a: Array, b: Array) -> Array:
    return np.asarray((a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1])
                      - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0]))


def _segments_intersect(s: Array, e: Array, a: Array, b: Array) -> BoolArray:
    """(N, 2) segments s-e against (E, 2) segments a-b -> (N, E) they share a point (touching or collinear overlap
    included)."""
    S, E_ = s[:, None, :], e[:, None, :]
    A, B = a[None, :, :], b[None, :, :]
    d1, d2 = _cross(A, B, S), _cross(A, B, E_)
    d3, d4 = _cross(S, E_, A), _cross(S, E_, B)
    proper = (((d1 > 0) & (d2 < 0)) | ((d1 < 0) & (d2 > 0))) & (((d3 > 0) & (d4 < 0)) | ((d3 < 0) & (d4 > 0)))

    def on(o: Array, q: Array, r: Array, d: Array) -> BoolArray:  # r on segment o-q, given collinear (d == 0)
        return np.asarray((d == 0) & (np.minimum(o[..., 0], q[..., 0]) <= r[..., 0])
                          & (r[..., 0] <= np.maximum(o[..., 0], q[..., 0]))
                          & (np.minimum(o[..., 1], q[..., 1]) <= r[..., 1])
                          & (r[..., 1] <= np.maximum(o[..., 1], q[..., 1])))

    touch = on(A, B, S, d1) | on(A, B, E_, d2) | on(S, E_, A, d3) | on(S, E_, B, d4)
    return np.asarray(proper | touch)


def _segment_segment_distance(s: Array, e: Array, a: Array, b: Array) -> Array:
    """(N, E) the least distance between segment s_i-e_i and edge a_j-b_j, m (0 when they meet)."""
    ends = np.minimum(_point_segment_distance(s, a, b), _point_segment_distance(e, a, b))
    starts = np.minimum(_point_segment_distance(a, s, e), _point_segment_distance(b, s, e)).T
    dist = np.minimum(ends, starts)
    return np.where(_segments_intersect(s, e, a, b), 0.0, dist)


def _area_m2(ring: Array) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * abs(float(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1])))


# -- parsing ---------------------------------------------------------------------------------------------------------
def load_fence(path: str | Path) -> Fence:
    """Read and check a fence file; FenceError (one line, naming the file) for anything unusable."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise FenceError(f"fence {str(p)!r}: cannot read: {exc.strerror or exc}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise FenceError(f"fence {str(p)!r}: larger than {MAX_FILE_BYTES // 2**20} MiB: not a fence")
    if p.suffix.lower() in fence_formats.SUFFIXES:  # a ground station's file: QGC .plan, MP .poly/.fen, KML/KMZ
        try:
            obj = fence_formats.fence_geojson(raw, p.suffix)
        except (ValueError, KeyError, TypeError, IndexError, RecursionError) as exc:
            raise FenceError(f"fence {str(p)!r}: {str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__}"
                             ) from None
        try:
            return parse_fence(obj)
        except FenceError as exc:
            raise FenceError(f"fence {str(p)!r}: {exc}") from None
    try:
        obj = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise FenceError(f"fence {str(p)!r}: not UTF-8 text (RFC 7946 GeoJSON is UTF-8 JSON)") from None
    except (ValueError, RecursionError) as exc:
        raise FenceError(f"fence {str(p)!r}: not JSON: {str(exc).splitlines()[0][:200]}") from None
    try:
        return parse_fence(obj)
    except FenceError as exc:
        raise FenceError(f"fence {str(p)!r}: {exc}") from None


def parse_fence(obj: Any) -> Fence:
    """A decoded GeoJSON object -> Fence (see the module docstring); FenceError otherwise."""
    if not isinstance(obj, dict):
        raise FenceError("a GeoJSON object is expected (Polygon, Feature or FeatureCollection)")
    kind = obj.get("type")
    if kind == "FeatureCollection":
        features = obj.get("features")
        if not isinstance(features, list):
            raise FenceError("FeatureCollection without a 'features' list")
        fences: list[list[Any]] = []
        no_go: list[list[Any]] = []
        ignored = 0
        for i, feat in enumerate(features):
            geom = _feature_geometry(feat, f"feature {i}")
            if geom is None or geom.get("type") not in ("Polygon", "MultiPolygon"):
                ignored += 1
                continue
            rings = _polygon_rings(geom, f"feature {i}")
            props = feat.get("properties")
            if isinstance(props, dict) and props.get("rssiloc") == NO_GO:
                no_go.append(rings[0])
                no_go.extend(rings[1:])  # a hole in a no-go zone is still no-go: its ring is only one more boundary
            else:
                fences.append(rings)
        if len(fences) != 1:
            raise FenceError(f"the fence is one polygon feature, found {len(fences)} (mark no-go zones with "
                             f"properties {{\"rssiloc\": \"{NO_GO}\"}})")
        return _build(fences[0][0], fences[0][1:] + no_go, ignored)
    if kind == "Feature":
        geom = _feature_geometry(obj, "the feature")
        if geom is None:
            raise FenceError("the feature has no geometry")
        rings = _polygon_rings(geom, "the feature")
        return _build(rings[0], rings[1:], 0)
    if kind in ("Polygon", "MultiPolygon"):
        rings = _polygon_rings(obj, "the geometry")
        return _build(rings[0], rings[1:], 0)
    raise FenceError(f"unsupported GeoJSON type {kind!r}: use a Polygon, a Feature or a FeatureCollection")


def _feature_geometry(feat: Any, where: str) -> dict[str, Any] | None:
    if not isinstance(feat, dict) or feat.get("type") != "Feature":
        raise FenceError(f"{where}: not a GeoJSON Feature")
    geom = feat.get("geometry")
    if geom is None:
        return None
    if not isinstance(geom, dict):
        raise FenceError(f"{where}: its geometry is not a GeoJSON object")
    return geom


def _polygon_rings(geom: dict[str, Any], where: str) -> list[list[Any]]:
    kind, coords = geom.get("type"), geom.get("coordinates")
    if kind == "MultiPolygon":
        if not isinstance(coords, list) or len(coords) != 1:
            n = len(coords) if isinstance(coords, list) else "no"
            raise FenceError(f"{where}: a MultiPolygon of {n} parts; the fence is one polygon")
        coords = coords[0]
    elif kind != "Polygon":
        raise FenceError(f"{where}: geometry {kind!r} is not a Polygon")
    if not isinstance(coords, list) or not coords:
        raise FenceError(f"{where}: a Polygon's coordinates are a non-empty list of rings")
    return coords


def _ring(raw: Any, what: str) -> Array:
    """A ring's positions -> (V, 2) lon, lat degrees, closed, consecutive repeats dropped."""
    if not isinstance(raw, list):
        raise FenceError(f"{what}: a ring is a list of [lon, lat] positions")
    out = []
    for j, pos in enumerate(raw):
        if (not isinstance(pos, list) or len(pos) < 2
                or any(isinstance(v, bool) or not isinstance(v, int | float) for v in pos)):
            raise FenceError(f"{what}, position {j}: not [lon, lat] numbers: {str(pos)[:60]}")
        lon, lat = float(pos[0]), float(pos[1])
        if not (math.isfinite(lon) and math.isfinite(lat)):
            raise FenceError(f"{what}, position {j}: not finite")
        if not (-180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
            hint = " (lat, lon swapped? RFC 7946 is [lon, lat])" if -90 <= lon <= 90 and -180 <= lat <= 180 else ""
            raise FenceError(f"{what}, position {j}: [{lon:g}, {lat:g}] is not a longitude, latitude{hint}")
        out.append((lon, lat))
    if len(out) < 4:
        raise FenceError(f"{what}: {len(out)} positions; a closed ring has at least 4 (RFC 7946)")
    if out[0] != out[-1]:
        raise FenceError(f"{what}: not closed: the last position must equal the first (RFC 7946)")
    ring = np.array([p for k, p in enumerate(out) if k == 0 or p != out[k - 1]], dtype=float)
    if len(ring) < 4:
        raise FenceError(f"{what}: fewer than 3 distinct corners")
    return ring


def _build(exterior: Any, holes: list[Any], ignored: int) -> Fence:
    rings_ll = [_ring(exterior, "the fence")] + [_ring(h, f"no-go zone {i + 1}") for i, h in enumerate(holes)]
    if sum(len(r) for r in rings_ll) > MAX_VERTICES:
        raise FenceError(f"more than {MAX_VERTICES} corners: simplify the fence")
    ext = rings_ll[0]
    frame = LocalFrame(float(ext[:-1, 1].mean()), circular_mean_deg(ext[:-1, 0]))
    rings_xy = []
    for r in rings_ll:
        x, y = frame.to_local(r[:, 1], r[:, 0])
        rings_xy.append(np.stack([x, y], axis=1))
    if float(np.abs(np.concatenate(rings_xy)).max()) > MAX_EXTENT_M:
        raise FenceError(f"extends more than {MAX_EXTENT_M / 1000:g} km from its centre: not a flight area")
    _check_crossings(rings_xy)
    for i, r in enumerate(rings_xy):
        what = "the fence" if i == 0 else f"no-go zone {i}"
        if _area_m2(r) < MIN_AREA_M2:
            raise FenceError(f"{what}: encloses no area")
    outer = Fence(frame, (rings_xy[0],), (ext,))
    for i, r in enumerate(rings_xy[1:], start=1):
        if not outer.points_inside_xy(r[:-1]).all():
            raise FenceError(f"no-go zone {i} is not inside the fence")
        for k, other in enumerate(rings_xy[1:i], start=1):
            if Fence(frame, (other,), (ext,)).points_inside_xy(r[:1]).any() or \
                    Fence(frame, (r,), (ext,)).points_inside_xy(other[:1]).any():
                raise FenceError(f"no-go zones {k} and {i} overlap: merge them")
    return Fence(frame, tuple(rings_xy), tuple(rings_ll), ignored)


def _check_crossings(rings_xy: list[Array]) -> None:
    """No edge of any ring meets another edge, except a ring's consecutive edges at their shared corner."""
    a = np.concatenate([r[:-1] for r in rings_xy])
    b = np.concatenate([r[1:] for r in rings_xy])
    ring_of = np.concatenate([np.full(len(r) - 1, i) for i, r in enumerate(rings_xy)])
    index = np.concatenate([np.arange(len(r) - 1) for r in rings_xy])
    size = np.concatenate([np.full(len(r) - 1, len(r) - 1) for r in rings_xy])
    meet = _segments_intersect(a, b, a, b)
    same = ring_of[:, None] == ring_of[None, :]
    gap = np.abs(index[:, None] - index[None, :])
    adjacent = same & ((gap <= 1) | (gap == size[:, None] - 1))
    bad = np.argwhere(meet & ~adjacent)
    if len(bad):
        i, j = (int(v) for v in bad[0])
        where = ["the fence" if ring_of[k] == 0 else f"no-go zone {ring_of[k]}" for k in (i, j)]
        raise FenceError(f"{where[0]} edge {index[i] + 1} crosses {where[1]} edge {index[j] + 1}: "
                         f"rings must not cross themselves or each other")

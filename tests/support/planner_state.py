"""Planner inputs for the strategy tests: a square fence about a frame's origin, positions, estimates and the
SearchState the strategies choose from, and one that has flown (readings along given points)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from rssiloc.schemas.messages import Estimate, VehiclePosition
from rssiloc.services.planner.search_state import ChannelView, SampleTrack, SearchState
from rssiloc.services.runtime.airframes import MULTIROTOR, AirframeLimits
from rssiloc.services.runtime.geo.fence import Fence, parse_fence
from rssiloc.services.runtime.geo.frame import LocalFrame

FRAME = LocalFrame(35.72, -78.69)


def ll(x: float, y: float) -> tuple[float, float]:
    lat, lon = FRAME.to_geodetic([x], [y])
    return float(lat[0]), float(lon[0])


def box_fence(half_x: float = 400.0, half_y: float = 400.0, hole: tuple[float, float, float] | None = None) -> Fence:
    """A rectangle about FRAME's centre (m), with an optional square no-go zone (x, y, half side m)."""
    def ring(pts: list[tuple[float, float]]) -> list[list[float]]:
        out = [[ll(x, y)[1], ll(x, y)[0]] for x, y in pts]
        return [*out, out[0]]
    rings = [ring([(-half_x, -half_y), (half_x, -half_y), (half_x, half_y), (-half_x, half_y)])]
    if hole is not None:
        hx, hy, h = hole
        rings.append(ring([(hx - h, hy - h), (hx - h, hy + h), (hx + h, hy + h), (hx + h, hy - h)]))
    return parse_fence({"type": "Polygon", "coordinates": rings})


def estimate(x: float, y: float, cov: tuple[float, float, float], r95: float, channel: int = 0,
             ambiguous: bool = False) -> Estimate:
    lat, lon = ll(x, y)
    return Estimate(t_ns=10**18, vehicle="v1", channel=channel, site="gcs", method="ml", lat=lat, lon=lon,
                    n_samples=200, iteration_error=4.0, p0_dbm=-45.0, d0_m=100.0, n=2.5, cov_ee_m2=cov[0],
                    cov_en_m2=cov[1], cov_nn_m2=cov[2], radius95_m=r95, ambiguous=ambiguous)


def position(x: float, y: float, ve: float = 0.0, vn: float = 0.0) -> VehiclePosition:
    lat, lon = ll(x, y)
    return VehiclePosition(t_ns=10**18, vehicle="v1", lat=lat, lon=lon, alt_m=140.0, rel_alt_m=40.0, vn_mps=vn,
                           ve_mps=ve)


def state(ests: Mapping[int, Estimate | None], pos: VehiclePosition, fence: Fence | None = None,
          airframe: AirframeLimits = MULTIROTOR, found: frozenset[int] = frozenset(),
          time_left_s: float = 500.0) -> SearchState:
    return SearchState("v1", pos, {c: ChannelView(c, e, None, SampleTrack.empty()) for c, e in ests.items()},
                       found, airframe, fence or box_fence(), 40.0, 20.0, 100.0, time_left_s, 20.0)


def local(wp_lat: float, wp_lon: float) -> tuple[float, float]:
    x, y = FRAME.to_local([wp_lat], [wp_lon])
    return float(x[0]), float(y[0])


def flown(st: SearchState, xy: np.ndarray, est: Estimate | None = None) -> SearchState:
    """`st` with readings taken along the points xy (N, 2) m, 1 s apart, and the channel's estimate `est`."""
    lat, lon = FRAME.to_geodetic(xy[:, 0], xy[:, 1])
    n = len(xy)
    track = SampleTrack(np.arange(n, dtype=np.int64) * 10**9, lat, lon, np.full(n, 140.0), np.full(n, 40.0),
                        np.full(n, -60.0))
    return SearchState(st.vehicle, st.position, {0: ChannelView(0, est, None, track)}, st.found, st.airframe,
                       st.fence, st.alt_m, st.alt_min_m, st.alt_max_m, st.time_left_s, st.found_radius_m)

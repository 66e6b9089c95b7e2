"""The largest pairwise distance of N points without an N x N matrix: the diameter lies between convex-hull vertices."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.spatial import ConvexHull, QhullError

from rssiloc.services.runtime.geo.frame import haversine_m

Array = npt.NDArray[np.float64]


def hull_vertices(x_m: Array, y_m: Array) -> npt.NDArray[np.intp]:
    """Indices (H,) of the points on the convex hull of (x, y) (N,) metres; for collinear or coincident points, the
    two extreme points along the principal axis (which are the diameter's ends)."""
    n = x_m.size
    if n <= 3:
        return np.arange(n)
    pts = np.column_stack((x_m, y_m))
    try:
        return np.asarray(ConvexHull(pts).vertices, dtype=np.intp)
    except QhullError:
        centred = pts - pts.mean(axis=0)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        t = centred @ vt[0]
        return np.asarray([int(np.argmin(t)), int(np.argmax(t))], dtype=np.intp)


def max_pairwise_haversine_m(lat_deg: Array, lon_deg: Array, x_m: Array, y_m: Array) -> float:
    """max over i, j of the paper's H(p_i, p_j), metres, in O(N log N + H^2).

    lat/lon (N,) degrees for the haversine; x, y (N,) the same points in a local conformal frame, used only to find
    the hull (within a survey area the frame's distortion is ~1e-6, so the hull vertices are the same).
    """
    if lat_deg.size < 2:
        return 0.0
    v = hull_vertices(x_m, y_m)
    la, lo = lat_deg[v], lon_deg[v]
    d = haversine_m(la[:, None], lo[:, None], la[None, :], lo[None, :])
    return float(d.max())

"""GeoJSON export (RFC 7946, lon/lat order) of a report: the track, every estimate, the truth — for QGIS."""

from __future__ import annotations

from typing import Any

from rssiloc.services.offline.report.analysis import Analysis

MAX_TRACK_POINTS = 5000  # a LineString for a map; decimate long flights


def feature_collection(analysis: Analysis) -> dict[str, Any]:
    features: list[dict[str, Any]] = []
    for view in analysis.channels:
        lat, lon = view.frame.to_geodetic(view.x, view.y)
        step = max(1, lat.size // MAX_TRACK_POINTS)
        features.append({
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": [[float(a), float(b)] for a, b in
                                                                zip(lon[::step], lat[::step], strict=True)]},
            "properties": {"kind": "track", "vehicle": view.vehicle, "channel": view.channel,
                           "samples": int(view.x.size)},
        })
        for method, its in view.estimates.items():
            for est in its:
                err = view.error_m(est)
                features.append({
                    "type": "Feature",
                    "geometry": {"type": "Point", "coordinates": [est.lon, est.lat]},
                    "properties": {"kind": "estimate", "final": est is its[-1], "method": method,
                                   "channel": est.channel, "iteration": est.iteration, "n_samples": est.n_samples,
                                   "t_ns": est.t_ns, "error_m": err},
                })
        if view.truth is not None:
            features.append({
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": [view.truth.lon, view.truth.lat]},
                "properties": {"kind": "truth", "channel": view.channel},
            })
    if analysis.loiter is not None:
        lat0, lon0, radius = analysis.loiter
        features.append({"type": "Feature", "geometry": {"type": "Point", "coordinates": [lon0, lat0]},
                         "properties": {"kind": "first-loiter-centre", "radius_m": radius}})
    return {"type": "FeatureCollection", "features": features}

"""`rssiloc report FILE.mcap|FILE.csv --out report.html [--png FILE] [--geojson FILE] [--truth truth.json]
[--tiles URL_TEMPLATE|FILE.mbtiles]`.

Runs the estimator engine over the file (as `rssiloc estimate` does) and writes a self-contained HTML page with a
map a person understands at a glance: the first method (ml by default) with its 95% region, the other methods as
lighter markers, latitude/longitude on the map's edges, the calibration, the paper's clusters and kept nodes, each
method's estimate per iteration, the planner's planned path and commands when recorded and, when the truth is known
(recorded from the simulator, or --truth), a table of errors. Offline by default; --tiles draws a basemap.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from rssiloc.services.estimator.cli_args import (
    add_calibration_args,
    add_method_args,
    engine_config,
    parse_beacon,
    parse_channels,
    parse_methods,
)
from rssiloc.services.estimator.engine import DEFAULT_METHOD, Beacon
from rssiloc.services.offline.report.analysis import Analysis, analyse
from rssiloc.services.offline.report.data import ReportInput, load_report_input
from rssiloc.services.offline.report.exports import write_exports
from rssiloc.services.offline.report.figure import render
from rssiloc.services.offline.report.html import render_html
from rssiloc.services.runtime.bus.service import add_common_args, one_line_errors, setup_logging
from rssiloc.services.runtime.geo.fence import load_fence
from rssiloc.services.runtime.geo.tiles import TileSource, default_cache_dir, open_tiles

log = logging.getLogger("rssiloc.report")
DEFAULT_METHODS = (DEFAULT_METHOD, "svd", "paper")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rssiloc report", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", type=Path, metavar="FILE", help="an MCAP recorded by rssiloc, or a CSV")
    p.add_argument("--out", type=Path, default=Path("report.html"), help="HTML page to write (default report.html)")
    p.add_argument("--png", type=Path, default=None, help="the map PNG (default: beside --out, same name)")
    p.add_argument("--geojson", type=Path, default=None, help="also export track, estimates and truth as GeoJSON")
    p.add_argument("--kml", type=Path, default=None, metavar="FILE.kml|FILE.kmz",
                   help="also export the report's map (track, estimates, 95%% regions, truth, plans) as KML or KMZ "
                        "(Google Earth, QGroundControl overlays)")
    p.add_argument("--mission", type=Path, default=None, metavar="FILE.plan|FILE.waypoints",
                   help="also write the ground search as a mission: each final estimate of the primary method and "
                        "its 95%% region's boundary (QGroundControl .plan, Mission Planner .waypoints)")
    p.add_argument("--json", action="store_true",
                   help="print the files written and each channel's final estimates and errors as one JSON object")
    p.add_argument("--truth", type=Path, default=None, help="truth JSON written by `rssiloc simulate --truth`")
    p.add_argument("--fence", type=Path, default=None, metavar="FILE",
                   help="a geofence to draw on the map (GeoJSON, QGC .plan, Mission Planner .fen/.poly, KML/KMZ); "
                        "default: the one the recording carries on /map/fence (`rssiloc recorder --fence`)")
    p.add_argument("--method", type=parse_methods, default=DEFAULT_METHODS,
                   help=f"methods, the first drawn with its 95%% region (default {','.join(DEFAULT_METHODS)})")
    p.add_argument("--tiles", default=None, metavar="URL_TEMPLATE|FILE.mbtiles",
                   help="draw a basemap: a slippy-map template such as https://tile.openstreetmap.org/{z}/{x}/{y}.png "
                        "(fetched, cached) or a raster .mbtiles file (default: none, nothing fetched)")
    p.add_argument("--tile-cache", type=Path, default=None, metavar="DIR",
                   help=f"where fetched tiles are kept (default {default_cache_dir()})")
    p.add_argument("--tiles-attribution", default=None, metavar="TEXT",
                   help="the basemap's attribution printed on the map (default: the tile source's)")
    p.add_argument("--channels", type=parse_channels, default=None, help="channels (default all)")
    p.add_argument("--beacon", type=parse_beacon, default=None, metavar="CHANNEL,LAT,LON[,HEIGHT_M]",
                   help="reference beacon for first-loiter calibration (default: the truth's beacon, if known)")
    add_calibration_args(p)
    add_method_args(p)
    add_common_args(p, zenoh_flags=False)
    return one_line_errors(p)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    problem = file_problem(args)
    if problem is not None:
        return refuse(problem, None)
    tiles: TileSource | None = None
    if args.tiles is not None:
        try:
            tiles = open_tiles(args.tiles, args.tile_cache, args.tiles_attribution)
        except ValueError as exc:
            return refuse(str(exc), None)
    try:
        inp = load_report_input(args.file, args.truth)
    except (OSError, ValueError) as exc:
        return refuse(str(exc), tiles)
    if args.fence is not None:
        try:
            inp.fence = load_fence(args.fence)
        except (OSError, ValueError) as exc:
            return refuse(f"--fence {args.fence}: {exc}", tiles)
    config = engine_config(parser, args, "report", beacon_of(args.beacon, inp))
    analysis = analyse(inp, config)
    png = args.png or args.out.with_suffix(".png")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    try:
        svg = render(analysis, png, tiles)
    finally:
        if tiles is not None:
            tiles.close()
    render_html(inp, analysis, svg, args.out, basemap_note(tiles))
    write_exports(analysis, args.file.name, args.geojson, args.kml, args.mission)
    if args.json:
        print(json.dumps(summary(analysis, args.out, png, args.geojson)))
        return 0
    print(f"report: {args.out} (map {png})")
    for label, path in (("geojson", args.geojson), ("kml", args.kml), ("mission", args.mission)):
        if path:
            print(f"{label}: {path}")
    return 0


def file_problem(args: argparse.Namespace) -> str | None:
    """Why the input file or an output's name cannot work (one line), or None."""
    if not args.file.is_file():
        return f"no such file: {args.file}"
    for flag, path, suffixes in (("--kml", args.kml, (".kml", ".kmz")), ("--mission", args.mission,
                                                                          (".plan", ".waypoints"))):
        if path is not None and path.suffix.lower() not in suffixes:
            return f"{flag} {path}: the file must end in {' or '.join(suffixes)}"
    return None


def refuse(problem: str, tiles: TileSource | None) -> int:
    """Close the basemap, say why on stderr in one line: exit status 2."""
    if tiles is not None:
        tiles.close()
    print(f"rssiloc report: {problem}", file=sys.stderr)
    return 2


def beacon_of(flag: Beacon | None, inp: ReportInput) -> Beacon | None:
    """--beacon, else the truth's beacon when the truth is known, else None."""
    if flag is None and inp.truth is not None:
        known = [t for t in inp.truth.transmitters if t.role == "beacon"]
        if known:
            return parse_beacon(f"{known[0].channel},{known[0].lat},{known[0].lon},{known[0].height_m}")
    return flag


def basemap_note(tiles: TileSource | None) -> str | None:
    """The page's line on the basemap and the tiles it took (None without one); the tiles' counters are logged."""
    if tiles is None:
        return None
    got = ", ".join(f"{k} {v}" for k, v in sorted(tiles.counters.items())) or "none"
    log.info("basemap tiles: %s", got)
    return f"Basemap: {tiles.attribution} (tiles: {got})."


def summary(analysis: Analysis, out: Path, png: Path, geojson: Path | None) -> dict[str, object]:
    """The report as data: its files, and per channel every method's final estimate with its error to the truth."""
    channels = []
    for v in analysis.channels:
        finals = {}
        for method in analysis.methods:
            est = v.final(method)
            if est is not None:
                finals[method] = {"lat": est.lat, "lon": est.lon, "radius95_m": est.radius95_m,
                                  "n_samples": est.n_samples, "t_ns": est.t_ns, "error_m": v.error_m(est)}
        channels.append({"vehicle": v.vehicle, "channel": v.channel, "samples": int(v.x.size), "final": finals,
                         "truth": None if v.truth is None else {"lat": v.truth.lat, "lon": v.truth.lon}})
    return {"report": str(out), "map": str(png), "geojson": None if geojson is None else str(geojson),
            "every": analysis.every, "channels": channels}


if __name__ == "__main__":
    sys.exit(main())

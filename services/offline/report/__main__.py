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
from rssiloc.services.estimator.engine import DEFAULT_METHOD
from rssiloc.services.offline.report.analysis import analyse
from rssiloc.services.offline.report.data import load_report_input
from rssiloc.services.offline.report.figure import render
from rssiloc.services.offline.report.geojson import feature_collection
from rssiloc.services.offline.report.html import render_html
from rssiloc.services.runtime.service import add_common_args, one_line_errors, setup_logging
from rssiloc.services.runtime.tiles import TileSource, default_cache_dir, open_tiles

log = logging.getLogger("rssiloc.report")
DEFAULT_METHODS = (DEFAULT_METHOD, "svd", "paper")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rssiloc report", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", type=Path, metavar="FILE", help="an MCAP recorded by rssiloc, or a CSV")
    p.add_argument("--out", type=Path, default=Path("report.html"), help="HTML page to write (default report.html)")
    p.add_argument("--png", type=Path, default=None, help="the map PNG (default: beside --out, same name)")
    p.add_argument("--geojson", type=Path, default=None, help="also export track, estimates and truth as GeoJSON")
    p.add_argument("--truth", type=Path, default=None, help="truth JSON written by `rssiloc simulate --truth`")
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
    if not args.file.is_file():
        print(f"rssiloc report: no such file: {args.file}", file=sys.stderr)
        return 2
    tiles: TileSource | None = None
    if args.tiles is not None:
        try:
            tiles = open_tiles(args.tiles, args.tile_cache, args.tiles_attribution)
        except ValueError as exc:
            print(f"rssiloc report: {exc}", file=sys.stderr)
            return 2
    try:
        inp = load_report_input(args.file, args.truth)
    except (OSError, ValueError) as exc:
        if tiles is not None:
            tiles.close()
        print(f"rssiloc report: {exc}", file=sys.stderr)
        return 2
    beacon = args.beacon
    if beacon is None and inp.truth is not None:
        known = [t for t in inp.truth.transmitters if t.role == "beacon"]
        if known:
            beacon = parse_beacon(f"{known[0].channel},{known[0].lat},{known[0].lon},{known[0].height_m}")
    config = engine_config(parser, args, "report", beacon)
    analysis = analyse(inp, config)
    png = args.png or args.out.with_suffix(".png")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    try:
        svg = render(analysis, png, tiles)
    finally:
        if tiles is not None:
            tiles.close()
    basemap = None
    if tiles is not None:
        got = ", ".join(f"{k} {v}" for k, v in sorted(tiles.counters.items())) or "none"
        basemap = f"Basemap: {tiles.attribution} (tiles: {got})."
        log.info("basemap tiles: %s", got)
    render_html(inp, analysis, svg, args.out, basemap)
    print(f"report: {args.out} (map {png})")
    if args.geojson:
        args.geojson.write_text(json.dumps(feature_collection(analysis), ensure_ascii=False))
        print(f"geojson: {args.geojson}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""`rssiloc report FILE.mcap|FILE.csv --out report.html [--png FILE] [--geojson FILE] [--truth truth.json]`.

Runs the estimator engine over the file (as `rssiloc estimate` does) and writes a self-contained HTML page with a
map a person understands at a glance, the calibration, the paper's clusters and kept nodes, each method's estimate
per iteration and, when the truth is known (recorded from the simulator, or --truth), a table of errors.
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
from rssiloc.services.offline.report.analysis import analyse
from rssiloc.services.offline.report.data import load_report_input
from rssiloc.services.offline.report.figure import render
from rssiloc.services.offline.report.geojson import feature_collection
from rssiloc.services.offline.report.html import render_html
from rssiloc.services.runtime.service import add_common_args, one_line_errors, setup_logging

log = logging.getLogger("rssiloc.report")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rssiloc report", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", type=Path, metavar="FILE", help="an MCAP recorded by rssiloc, or a CSV")
    p.add_argument("--out", type=Path, default=Path("report.html"), help="HTML page to write (default report.html)")
    p.add_argument("--png", type=Path, default=None, help="the map PNG (default: beside --out, same name)")
    p.add_argument("--geojson", type=Path, default=None, help="also export track, estimates and truth as GeoJSON")
    p.add_argument("--truth", type=Path, default=None, help="truth JSON written by `rssiloc simulate --truth`")
    p.add_argument("--method", type=parse_methods, default=("svd", "paper"), help="methods (default svd,paper)")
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
    try:
        inp = load_report_input(args.file, args.truth)
    except (OSError, ValueError) as exc:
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
    render(analysis, png)
    render_html(inp, analysis, png, args.out)
    print(f"report: {args.out} (map {png})")
    if args.geojson:
        args.geojson.write_text(json.dumps(feature_collection(analysis)))
        print(f"geojson: {args.geojson}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""`rssiloc mavlink dialect [--install-pymavlink]`: the rssiloc dialect for stock MAVLink tools;
`rssiloc mavlink fence --mavlink CONN --fence FILE`: the fence as the autopilot's own geofence (fence_upload.py).

Without a flag it prints where the dialect XML and this package's generated module are. With --install-pymavlink it
copies `rssiloc.xml` into the importable pymavlink's `dialects/v20/` and generates `rssiloc.py` there (mavgen, wire
protocol 2.0, with that pymavlink's common.xml), so that `mavlogdump.py --dialect rssiloc FLIGHT.tlog` (and any
`mavutil.mavlink_connection(..., dialect="rssiloc")`) decodes RSSI_SCAN. It writes into pymavlink, so it is run by
whoever owns that pymavlink (root for a system install, the user for a venv); nothing else ever writes there.
`--into PATH` installs into another environment's pymavlink instead (MAVProxy's own, say): PATH is that pymavlink's
package directory, its dialects/v20 directory, or the Python interpreter of that environment. `--json` prints the
paths as one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from rssiloc.services.runtime.bus.arg_types import positive
from rssiloc.services.runtime.bus.service import arg_error, one_line_errors
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rssiloc mavlink", description=__doc__.split("\n\n")[0], allow_abbrev=False)
    sub = p.add_subparsers(dest="what", required=True, metavar="dialect|fence")
    d = sub.add_parser("dialect", allow_abbrev=False,  # an abbreviated flag must not write into pymavlink
                       help="where the rssiloc dialect is; --install-pymavlink for stock tools")
    d.add_argument("--install-pymavlink", action="store_true",
                   help="copy rssiloc.xml into pymavlink's dialects/v20 and generate rssiloc.py there "
                        "(then: mavlogdump.py --dialect rssiloc FLIGHT.tlog)")
    d.add_argument("--into", type=Path, default=None, metavar="PATH",
                   help="with --install-pymavlink: another environment's pymavlink (its package directory, its "
                        "dialects/v20, or that environment's python), e.g. MAVProxy's")
    d.add_argument("--json", action="store_true", help="print the paths as one JSON object")
    one_line_errors(d)
    f = sub.add_parser("fence", allow_abbrev=False,
                       help="push a fence file to the autopilot's own geofence, read it back, enable it")
    f.add_argument("--mavlink", required=True, metavar="CONN", help="the autopilot's link (tcp:, udpin:, DEVICE)")
    f.add_argument("--fence", required=True, metavar="FILE", help="the fence (GeoJSON, .plan, .poly/.fen, KML/KMZ)")
    f.add_argument("--action", type=int, default=1, choices=range(0, 8), metavar="N",
                   help="FENCE_ACTION on a breach (ArduPilot: 1 RTL, the default; 2 land; 0 report only)")
    f.add_argument("--no-enable", action="store_true", help="upload and read back only; leave FENCE_* as they are")
    f.add_argument("--timeout-s", type=positive(600.0), default=5.0, metavar="S",
                   help="wait for each answer this long (default 5)")
    f.add_argument("--json", action="store_true", help="print what was pushed and read back as one JSON object")
    one_line_errors(f)
    return one_line_errors(p)


def push_fence(args: argparse.Namespace) -> int:
    """`rssiloc mavlink fence`: upload, read back and compare, enable; exit 1 if the autopilot refused or differs."""
    from pymavlink import mavutil

    from rssiloc.services.runtime.geo.fence import FenceError, load_fence
    from rssiloc.services.runtime.geo.fence_items import fence_items
    from rssiloc.services.runtime.geo.fence_upload import FenceLink, FenceUploadError

    try:
        items = fence_items(load_fence(args.fence))
    except FenceError as exc:
        return arg_error("rssiloc mavlink fence", str(exc))
    try:
        m = mavutil.mavlink_connection(args.mavlink, source_system=255, source_component=190)
    except Exception as exc:  # pymavlink raises many kinds for a bad, busy or refused connection
        print(f"rssiloc mavlink fence: cannot open --mavlink {args.mavlink}: {exc}", file=sys.stderr)
        return 1
    try:
        hb = m.wait_heartbeat(timeout=max(args.timeout_s, 10.0))
        if hb is None:
            print(f"rssiloc mavlink fence: no HEARTBEAT on {args.mavlink}", file=sys.stderr)
            return 1
        link = FenceLink(m, hb.get_srcSystem(), hb.get_srcComponent(), args.timeout_s)
        link.upload(items)
        back = link.download()
        params = {} if args.no_enable else link.enable(args.action)
    except FenceUploadError as exc:
        print(f"rssiloc mavlink fence: {exc}", file=sys.stderr)
        return 1
    finally:
        m.close()
    same = back == items
    if args.json:
        print(json.dumps({"pushed": len(items), "read_back": len(back), "equal": same, "params": params}))
    else:
        print(f"pushed {len(items)} fence vertices, read back {len(back)}: {'equal' if same else 'DIFFERENT'}"
              + "".join(f"; {k} {v:g}" for k, v in params.items()))
    return 0 if same else 1


def install_pymavlink(target: Path | None = None) -> tuple[Path, Path]:
    """rssiloc.xml and the module generated from it in `target` (pymavlink's dialects/v20 by default)."""
    target = mavlink_dialect.stock_dir() if target is None else target
    xml = target / "rssiloc.xml"
    module = mavlink_dialect.generate(target / "rssiloc.py", include_dir=target)
    mavlink_dialect.write_atomic(xml, mavlink_dialect.XML.read_bytes())  # beside it, as pymavlink's dialects are
    return xml, module


def dialects_dir(path: Path) -> Path:
    """pymavlink's dialects/v20 for --into PATH: that directory, a pymavlink package directory, or a Python
    interpreter whose pymavlink it is (ValueError with one line if none of them)."""
    if path.is_dir() and (path / "common.xml").is_file():
        return path
    if path.is_dir() and (path / "dialects" / "v20" / "common.xml").is_file():
        return path / "dialects" / "v20"
    if path.is_file() and os.access(path, os.X_OK):
        code = "import os, pymavlink; print(os.path.dirname(pymavlink.__file__))"
        try:
            out = subprocess.run([str(path), "-c", code], capture_output=True, text=True, timeout=60, check=True)
        except (OSError, subprocess.SubprocessError) as exc:
            raise ValueError(f"--into {path}: that python has no pymavlink ({exc})") from None
        return dialects_dir(Path(out.stdout.strip()))
    raise ValueError(f"--into {path}: not a pymavlink package, its dialects/v20, or a python interpreter")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.what == "fence":
        return push_fence(args)
    if args.into is not None and not args.install_pymavlink:
        return arg_error("rssiloc mavlink dialect", "--into needs --install-pymavlink")
    if not args.install_pymavlink:
        paths = {"xml": str(mavlink_dialect.XML), "module": str(mavlink_dialect.MODULE_PATH),
                 "pymavlink_dialects": str(mavlink_dialect.stock_dir())}
        if args.json:
            print(json.dumps(paths))
            return 0
        print(f"xml     {paths['xml']}")
        print(f"module  {paths['module']}")
        print(f"pymavlink dialects  {paths['pymavlink_dialects']}  (--install-pymavlink puts rssiloc there)")
        return 0
    try:
        target = None if args.into is None else dialects_dir(args.into)
    except ValueError as exc:
        return arg_error("rssiloc mavlink dialect", str(exc))
    try:
        xml, module = install_pymavlink(target)
    except PermissionError as exc:
        print(f"rssiloc mavlink: cannot write {exc.filename or mavlink_dialect.stock_dir()}: permission denied "
              "(run it as the owner of that pymavlink)", file=sys.stderr)
        return 1
    except mavlink_dialect.DialectError as exc:
        print(f"rssiloc mavlink: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps({"installed": [str(xml), str(module)]}))
        return 0
    print(f"installed {xml}\ninstalled {module}\nnow: mavlogdump.py --dialect rssiloc FLIGHT.tlog")
    return 0


if __name__ == "__main__":
    sys.exit(main())

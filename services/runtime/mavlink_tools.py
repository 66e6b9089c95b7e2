"""`rssiloc mavlink dialect [--install-pymavlink]`: the rssiloc dialect for stock MAVLink tools.

Without a flag it prints where the dialect XML and this package's generated module are. With --install-pymavlink it
copies `rssiloc.xml` into the importable pymavlink's `dialects/v20/` and generates `rssiloc.py` there (mavgen, wire
protocol 2.0, with that pymavlink's common.xml), so that `mavlogdump.py --dialect rssiloc FLIGHT.tlog` (and any
`mavutil.mavlink_connection(..., dialect="rssiloc")`) decodes RSSI_SCAN. It writes into pymavlink, so it is run by
whoever owns that pymavlink (root for a system install, the user for a venv); nothing else ever writes there.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from rssiloc.services.runtime import mavlink_dialect
from rssiloc.services.runtime.service import one_line_errors


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rssiloc mavlink", description=__doc__.split("\n\n")[0], allow_abbrev=False)
    sub = p.add_subparsers(dest="what", required=True, metavar="dialect")
    d = sub.add_parser("dialect", allow_abbrev=False,  # an abbreviated flag must not write into pymavlink
                       help="where the rssiloc dialect is; --install-pymavlink for stock tools")
    d.add_argument("--install-pymavlink", action="store_true",
                   help="copy rssiloc.xml into pymavlink's dialects/v20 and generate rssiloc.py there "
                        "(then: mavlogdump.py --dialect rssiloc FLIGHT.tlog)")
    one_line_errors(d)
    return one_line_errors(p)


def install_pymavlink(target: Path | None = None) -> tuple[Path, Path]:
    """rssiloc.xml and the module generated from it in `target` (pymavlink's dialects/v20 by default)."""
    target = mavlink_dialect.stock_dir() if target is None else target
    xml = target / "rssiloc.xml"
    module = mavlink_dialect.generate(target / "rssiloc.py", include_dir=target)
    mavlink_dialect.write_atomic(xml, mavlink_dialect.XML.read_bytes())  # beside it, as pymavlink's dialects are
    return xml, module


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not args.install_pymavlink:
        print(f"xml     {mavlink_dialect.XML}")
        print(f"module  {mavlink_dialect.MODULE_PATH}")
        print(f"pymavlink dialects  {mavlink_dialect.stock_dir()}  (--install-pymavlink puts rssiloc there)")
        return 0
    try:
        xml, module = install_pymavlink()
    except PermissionError as exc:
        print(f"rssiloc mavlink: cannot write {exc.filename or mavlink_dialect.stock_dir()}: permission denied "
              "(run it as the owner of that pymavlink)", file=sys.stderr)
        return 1
    except mavlink_dialect.DialectError as exc:
        print(f"rssiloc mavlink: {exc}", file=sys.stderr)
        return 1
    print(f"installed {xml}\ninstalled {module}\nnow: mavlogdump.py --dialect rssiloc FLIGHT.tlog")
    return 0


if __name__ == "__main__":
    sys.exit(main())

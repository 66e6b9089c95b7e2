"""`rssiloc fleet-config`: the ground router's config for a fleet, rendered from the one-vehicle template.

    rssiloc fleet-config --template deploy/tls/gcs-router.json5.template --vehicles v1,v2,v3 \\
        --set GCS_ADDRESS=10.77.0.2 --set CA=/etc/rssiloc/ca.pem --set KEY=/etc/rssiloc/gcs.key \\
        --set CERT=/etc/rssiloc/gcs.pem --out /etc/rssiloc/gcs-router.json5

Every `${NAME}` of the template but `${VEHICLE}` is filled from `--set NAME=VALUE`; the vehicle's rules, subject and
policy are copied for each id of `--vehicles`, each tied to its own certificate CN and its own keys
(runtime/fleet/acl.py). zenoh parses the result before it is written (a template zenoh would refuse is an error
here, not at the router's start). The file is JSON (valid JSON5) with the template's settings that differ from
zenoh's defaults, and the access control whole (its meaning never hangs on a default); the template keeps the
comments that say why. An existing --out is never overwritten (exit 2); `-` writes to stdout.
"""

from __future__ import annotations

import argparse
import json
import string
import sys
from collections.abc import Sequence
from pathlib import Path

import zenoh

from rssiloc.services.runtime.bus.service import arg_error, one_line_errors
from rssiloc.services.runtime.fleet import acl as fleet_acl

PROG = "rssiloc fleet-config"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--template", type=Path, required=True, help="a router config template naming ${VEHICLE}")
    parser.add_argument("--vehicles", required=True, help="comma-separated vehicle ids (= their certificates' CNs)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="values",
                        help="fill ${NAME} of the template (repeatable)")
    parser.add_argument("--out", required=True, help="the config file to write (never overwritten), or -")
    return one_line_errors(parser)


def render(template_text: str, vehicles: Sequence[str], values: dict[str, str]) -> str:
    """The fleet's config as JSON text; ValueError with one line for a missing ${NAME} or what zenoh refuses."""
    if "VEHICLE" in values:
        raise ValueError("--set VEHICLE: the vehicles come from --vehicles")
    try:
        text = string.Template(template_text).substitute({**values, "VEHICLE": fleet_acl.MARKER})
    except KeyError as exc:
        raise ValueError(f"the template needs --set {exc.args[0]}=...") from None
    except ValueError as exc:  # a stray `$` in the template
        raise ValueError(f"template: {exc}") from None
    try:
        one = json.loads(str(zenoh.Config.from_json5(text)))
    except Exception as exc:  # zenoh's ZError
        raise ValueError(f"zenoh refuses the rendered template: {str(exc).splitlines()[0]}") from None
    out = fleet_acl.minimal(one, json.loads(str(zenoh.Config())))
    # the access control whole, defaults included: its meaning must not hang on a later zenoh's defaults
    out["access_control"] = fleet_acl.expand(one["access_control"], vehicles)
    rendered = json.dumps(out, indent=2)
    try:
        zenoh.Config.from_json5(rendered)
    except Exception as exc:
        raise ValueError(f"zenoh refuses the fleet config: {str(exc).splitlines()[0]}") from None
    return rendered + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    values = {}
    for item in args.values:
        name, sep, value = item.partition("=")
        if not sep or not name:
            return arg_error(PROG, f"--set {item!r}: expected NAME=VALUE")
        values[name] = value
    out = None if args.out == "-" else Path(args.out)
    if out is not None and out.exists():
        return arg_error(PROG, f"--out {out} exists: not overwritten")
    try:
        vehicles = fleet_acl.check_vehicles(args.vehicles.split(","))
        text = render(args.template.read_text(), vehicles, values)
    except OSError as exc:
        return arg_error(PROG, f"--template {args.template}: {exc.strerror or exc}")
    except ValueError as exc:
        return arg_error(PROG, str(exc))
    header = (f"// rendered by `rssiloc fleet-config` from {args.template.name} for {len(vehicles)} vehicles: "
              f"{','.join(vehicles)}\n")
    if out is None:
        sys.stdout.write(header + text)
        return 0
    try:
        with out.open("x") as f:  # exclusive: a file that appeared meanwhile is not overwritten either
            f.write(header + text)
    except OSError as exc:
        return arg_error(PROG, f"--out {out}: {exc.strerror or exc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

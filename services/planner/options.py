"""The planner's flags: the argument parser, the checks of every flag and the fence file before any session opens,
and the PlannerConfig they make."""

from __future__ import annotations

import argparse

from rssiloc.schemas import keys
from rssiloc.services.planner.machine import AFTER_FOUND, DEFAULT_TIME_BUDGET_S, PlannerConfig
from rssiloc.services.planner.strategies import DEFAULT_STRATEGY, STRATEGY_TABLE
from rssiloc.services.runtime.airframes import AIRFRAMES
from rssiloc.services.runtime.bus.arg_types import finite, positive
from rssiloc.services.runtime.bus.service import add_common_args
from rssiloc.services.runtime.fleet import command_auth
from rssiloc.services.runtime.geo.fence import Fence, FenceError, load_fence


def parser(description: str | None) -> argparse.ArgumentParser:
    """`rssiloc planner`'s flags; `description` heads --help (the service's module docstring)."""
    p = argparse.ArgumentParser(prog="rssiloc planner", description=description,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--vehicle", required=True, help="vehicle id as ingest names it (v{system id})")
    p.add_argument("--fence", required=True, metavar="FILE",
                   help="geofence: a GeoJSON Polygon, Feature or FeatureCollection (RFC 7946 lon/lat; holes and "
                        "features with properties {\"rssiloc\": \"no-go\"} are no-go zones)")
    p.add_argument("--airframe", required=True, choices=sorted(AIRFRAMES), help="the aircraft's limits")
    p.add_argument("--alt-m", type=positive(5000.0), default=40.0, metavar="M",
                   help="altitude to search at, m above home (default 40)")
    p.add_argument("--alt-min-m", type=finite(-1000.0, 5000.0), default=None, metavar="M",
                   help="lowest waypoint altitude allowed, m above home (default --alt-m)")
    p.add_argument("--alt-max-m", type=finite(-1000.0, 5000.0), default=None, metavar="M",
                   help="highest waypoint altitude allowed, m above home (default --alt-m)")
    p.add_argument("--found-radius-m", type=positive(100_000.0), default=20.0, metavar="M",
                   help="a channel is found when its 95%% radius is at most this (default 20)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--advisory", dest="engage", action="store_false",
                      help="publish plans, command nothing (the default)")
    mode.add_argument("--engage", dest="engage", action="store_true",
                      help="also publish guidance commands, only while the autopilot is in GUIDED")
    p.set_defaults(engage=False)
    p.add_argument("--estimate-site", default="onboard", metavar="SITE",
                   help="whose ml estimates to plan on (default onboard: the estimator that survives link loss)")
    p.add_argument("--min-command-interval-s", type=finite(0.5, 3600.0), default=2.0, metavar="S",
                   help="at most one command per S seconds of source time (default 2)")
    p.add_argument("--strategy", choices=sorted(STRATEGY_TABLE), default=DEFAULT_STRATEGY,
                   help="how to search: " + "; ".join(f"{k}: {v[1]}" for k, v in STRATEGY_TABLE.items())
                        + f" (default {DEFAULT_STRATEGY})")
    p.add_argument("--after-found", choices=AFTER_FOUND, default="hand-back",
                   help="once every channel heard is found: hand-back (hold over the last estimate, the default) "
                        "or refine (go on shrinking the found regions until the time budget, then hand back)")
    p.add_argument("--time-budget-s", type=positive(86_400.0), default=DEFAULT_TIME_BUDGET_S, metavar="S",
                   help="search time from the first sample, s of source time; then the hand-back "
                        f"(default {DEFAULT_TIME_BUDGET_S:g})")
    p.add_argument("--command-key", default=None, metavar="FILE",
                   help="sign every command with this key (ingest's --command-key: 32 raw bytes, 64 hex digits, or a "
                        "passphrase; HMAC-SHA256), so ingest takes commands from this planner only")
    add_common_args(p)
    return p


def check(args: argparse.Namespace) -> None:
    """Every flag and the fence file, before any session: ValueError with one line (service_main exits 2)."""
    for flag, fn in (("--vehicle", lambda: keys.guidance_plan(args.vehicle)),
                     ("--estimate-site", lambda: keys.estimate("v", 0, args.estimate_site))):
        try:
            fn()
        except ValueError as exc:
            raise ValueError(f"{flag}: {exc}") from None
    lo = args.alt_m if args.alt_min_m is None else args.alt_min_m
    hi = args.alt_m if args.alt_max_m is None else args.alt_max_m
    if not lo <= args.alt_m <= hi:
        raise ValueError(f"--alt-m {args.alt_m:g} is outside the band --alt-min-m {lo:g} .. --alt-max-m {hi:g}")
    try:
        args.fence_obj = load_fence(args.fence)
    except FenceError as exc:
        raise ValueError(str(exc)) from None
    args.command_secret = command_auth.load_command_key(args.command_key)


def make_config(args: argparse.Namespace, fence: Fence) -> PlannerConfig:
    return PlannerConfig(
        vehicle=args.vehicle, fence=fence, airframe=AIRFRAMES[args.airframe], alt_m=args.alt_m,
        alt_min_m=args.alt_m if args.alt_min_m is None else args.alt_min_m,
        alt_max_m=args.alt_m if args.alt_max_m is None else args.alt_max_m,
        found_radius_m=args.found_radius_m, engage=args.engage,
        min_command_interval_s=args.min_command_interval_s, time_budget_s=args.time_budget_s,
        after_found=args.after_found)

"""Flag parsing shared by the live estimator and the offline `rssiloc estimate` / `rssiloc report`.

Every numeric flag is finite and in a physical range, checked by its argparse type: a bad value is one line and
exit 2 before anything runs (`--p0 nan` used to be accepted and silently give no estimate).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

from rssiloc.schemas import keys
from rssiloc.services.estimator.engine import DEFAULT_METHOD, METHODS, Beacon, EngineConfig, FixedCalibration
from rssiloc.services.estimator.paper import PaperParams
from rssiloc.services.runtime.bus.arg_types import finite, integer

P0_DBM = (-200.0, 50.0)  # as RssiSample's rssi_dbm: a P0 outside is no receiver's reading
D0_M = (0.01, 100_000.0)  # a reference distance, m
N_EXP = (0.5, 10.0)  # path-loss exponents, free space 2 to the worst clutter measured
HEIGHT_M = (-1000.0, 20_000.0)  # a transmitter's height above home, m (as alt_m in the CSV)
MAX_EVERY = 1_000_000


def key_chunk() -> Callable[[str], str]:
    """An argparse type: an id that is one key chunk (no '/', no wildcard)."""
    def parse(text: str) -> str:
        try:
            return keys.estimate(text, 0, "site").split("/")[1]
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = "id"
    return parse


def parse_methods(text: str) -> tuple[str, ...]:
    """'svd' | 'svd,paper' | 'all' -> method names."""
    if text.strip().lower() == "all":
        return METHODS
    names = tuple(m.strip() for m in text.split(",") if m.strip())
    bad = [m for m in names if m not in METHODS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown method {text!r}: choose from {', '.join(METHODS)} or all")
    return names


def parse_channels(text: str) -> frozenset[int] | None:
    """'all' -> None; '0,1,3' -> {0, 1, 3}."""
    if text.strip().lower() == "all":
        return None
    try:
        chans = frozenset(int(c) for c in text.split(",") if c.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"channels: 'all' or a comma list of integers, not {text!r}") from None
    if not chans or any(not 0 <= c <= 255 for c in chans):
        raise argparse.ArgumentTypeError(f"channels must be 0..255: {text!r}")
    return chans


def parse_beacon(text: str) -> Beacon:
    """'CHANNEL,LAT,LON[,HEIGHT_M]' -> Beacon."""
    parts = text.split(",")
    try:
        if len(parts) not in (3, 4):
            raise ValueError
        b = Beacon(int(parts[0]), float(parts[1]), float(parts[2]), float(parts[3]) if len(parts) == 4 else 0.0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"beacon: CHANNEL,LAT,LON[,HEIGHT_M], not {text!r}") from None
    ok = (all(math.isfinite(v) for v in (b.lat, b.lon, b.height_m)) and -90 < b.lat < 90 and -180 <= b.lon <= 180
          and 0 <= b.channel <= 255 and HEIGHT_M[0] <= b.height_m <= HEIGHT_M[1])
    if not ok:
        raise argparse.ArgumentTypeError(f"beacon out of range: {text!r} (channel 0..255, lat -90..90, lon -180..180, "
                                         f"height {HEIGHT_M[0]:g}..{HEIGHT_M[1]:g} m, all finite)")
    return b


def add_calibration_args(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("calibration (all three of --p0 --d0 --n, or none)")
    g.add_argument("--p0", type=finite(*P0_DBM), metavar="DBM", help="received power at d0, dBm")
    g.add_argument("--d0", type=finite(*D0_M), metavar="M", help="reference distance of --p0, m (e.g. 100)")
    g.add_argument("--n", dest="n_exp", type=finite(*N_EXP), metavar="EXP",
                   help=f"path-loss exponent ({N_EXP[0]:g}..{N_EXP[1]:g})")
    g.add_argument("--n-prior", type=finite(*N_EXP), default=2.0, metavar="N",
                   help="n used when the first loiter's ranges are too uniform to fit it (default 2.0)")


def add_method_args(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("method")
    g.add_argument("--m-a", type=finite(0.0, 1e6, open_lo=True), default=130.0, metavar="M",
                   help="paper: metres per K-means cluster, kappa = diameter / m_a (130 simulation, 50 real flights)")
    g.add_argument("--tx-height", type=finite(*HEIGHT_M), default=0.0, metavar="M",
                   help="transmitter height above home, m (default 0): ranges are slant ranges")
    g.add_argument("--every", type=integer(1, MAX_EVERY), default=50, metavar="N",
                   help="samples per iteration (default 50)")
    g.add_argument("--fuse", type=key_chunk(), default=None, metavar="GROUP",
                   help="fuse every vehicle's samples of a channel into one estimate, published as vehicle GROUP")
    g.add_argument("--no-posterior-region", dest="posterior_region", action="store_false",
                   help="ml: report the fit's local (sandwich) covariance and 95%% radius instead of the posterior "
                        "region under correlated shadowing (~40 ms less per update; overconfident where the "
                        "shadowing is correlated: docs/results.md)")


def fixed_calibration(parser: argparse.ArgumentParser, args: argparse.Namespace) -> FixedCalibration | None:
    given = [v is not None for v in (args.p0, args.d0, args.n_exp)]
    if any(given) and not all(given):
        parser.error("--p0, --d0 and --n go together")
    if not all(given):
        return None
    return FixedCalibration(args.p0, args.d0, args.n_exp)


def engine_config(parser: argparse.ArgumentParser, args: argparse.Namespace, site: str,
                  beacon: Beacon | None = None) -> EngineConfig:
    """The EngineConfig the flags of add_calibration_args / add_method_args (and --method, --channels, --beacon,
    --fuse where a command has them) describe; parser.error() for flags that contradict each other."""
    if args.every < 1:
        parser.error("--every must be >= 1")
    given = args.method or [(DEFAULT_METHOD,)]
    groups = [given] if isinstance(given, tuple) else given  # one --method, or several (action="append")
    methods = tuple(dict.fromkeys(m for ms in groups for m in ms))
    return EngineConfig(
        site=site, methods=methods, every=args.every, channels=args.channels,
        beacon=beacon if beacon is not None else args.beacon, fixed=fixed_calibration(parser, args),
        n_prior=args.n_prior, tx_height_m=args.tx_height, paper=PaperParams(m_a=args.m_a, every=args.every),
        fuse=getattr(args, "fuse", None), posterior_region=getattr(args, "posterior_region", True),
    )

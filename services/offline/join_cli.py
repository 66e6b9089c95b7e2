"""`rssiloc join TRACK RSSI --out OUT.csv`: an RSSI log kept by another device (rtl_power's CSV, or a CSV of
time_s/time_utc, rssi_dbm[, channel]) and a flight log (ArduPilot .bin, PX4 .ulg, .tlog, or a track CSV) -> the
CSV `rssiloc estimate` reads, each reading placed where the aircraft was. The two clocks' offset is estimated from
the readings (offline/join.py) unless given, and stated; OUT is never overwritten."""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from rssiloc.services.offline.join import Joined, fit_offset, join
from rssiloc.services.offline.rssi_logs import load_rssi_log, parse_timezone
from rssiloc.services.offline.tracks import TRACK_LOADERS, load_track
from rssiloc.services.runtime.bus.service import add_common_args, one_line_errors, setup_logging
from rssiloc.services.sensor.bands import parse_band

PROG = "rssiloc join"
MAX_OFFSET_S = 300.0  # default search: an SDR host without NTP drifts minutes over a season, not hours
MAX_WINDOW_S = 3600.0  # the widest search: 7,201 coarse candidates, ~25 s
COLUMNS = ("time_s", "lat", "lon", "alt_m", "channel", "rssi_dbm", "roll_deg", "pitch_deg", "yaw_deg")


def _seconds(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"not a finite number of seconds: {text!r}")
    return v


def _window(text: str) -> float:
    v = _seconds(text)
    if not 0.0 <= v <= MAX_WINDOW_S:
        raise argparse.ArgumentTypeError(f"{text!r}: the search window must be 0..{MAX_WINDOW_S:g} s (a larger "
                                         "offset: give it, roughly, with --clock-offset-s)")
    return v


def _band(text: str) -> object:
    try:
        return parse_band(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__)
    p.add_argument("track", type=Path, metavar="TRACK", help=f"flight log ({', '.join(sorted(TRACK_LOADERS))})")
    p.add_argument("rssi", type=Path, metavar="RSSI", help="RSSI log: rtl_power CSV, or CSV with time_s or time_utc, "
                   "rssi_dbm and optionally channel")
    p.add_argument("--out", "-o", type=Path, required=True, metavar="OUT.csv",
                   help="the joined CSV (time_s on the track's clock, alt_m above home); must not exist")
    p.add_argument("--channel", action="append", type=_band, default=[], metavar="CH=CENTER:WIDTH",
                   help="for an rtl_power log: channel CH is the band CENTER +- WIDTH/2 Hz, e.g. 0=433.92M:25k "
                        "(repeat)")
    p.add_argument("--rtl-power-linear", action="store_true", help="rtl_power ran with -L (linear power values)")
    p.add_argument("--timezone", default="UTC", metavar="TZ",
                   help="the zone of rtl_power's local time stamps: an IANA name or +HH:MM (default UTC)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--clock-offset-s", type=_seconds, default=None, metavar="S",
                   help="track time minus RSSI time, s, when known (default: estimated)")
    g.add_argument("--max-offset-s", type=_window, default=MAX_OFFSET_S, metavar="S",
                   help="estimate the offset within +-S (default %(default)s)")
    p.add_argument("--json", action="store_true", help="stdout: one JSON object (offset, counts, clocks)")
    add_common_args(p, zenoh_flags=False)
    return one_line_errors(p)


def write_new(path: Path, joined: Joined) -> None:
    """Write the CSV beside `path`, then link it into place: an existing file is never replaced (FileExistsError)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent or Path("."))
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(COLUMNS)
            for i in range(joined.t_s.size):
                att = ["" if not math.isfinite(v) else f"{v:.2f}" for v in joined.attitude_deg[i]]
                w.writerow([f"{joined.t_s[i]:.3f}", f"{joined.lat[i]:.8f}", f"{joined.lon[i]:.8f}",
                            f"{joined.rel_alt_m[i]:.2f}", int(joined.channel[i]), f"{joined.rssi_db[i]:.2f}", *att])
        os.link(tmp, path)
    finally:
        os.unlink(tmp)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level)
    if args.out.exists():
        print(f"{PROG}: {args.out} exists: refusing to overwrite it", file=sys.stderr)
        return 2
    try:
        tz = parse_timezone(args.timezone)
        track = load_track(args.track)
        log = load_rssi_log(args.rssi, list(args.channel), tz, args.rtl_power_linear)
        if args.clock_offset_s is not None:
            offset, source, fit = args.clock_offset_s, "given", None
        else:
            fit = fit_offset(track, log, args.max_offset_s)
            offset, source = fit.offset_s, "estimated"
        joined = join(track, log, offset)
        if joined.t_s.size:
            write_new(args.out, joined)
    except FileExistsError:
        print(f"{PROG}: {args.out} exists: refusing to overwrite it", file=sys.stderr)
        return 2
    except (OSError, ValueError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    rejected = dict(sorted(joined.rejected.items()))
    how = "" if fit is None else (f" (ml's robust cost per reading {fit.cost:.3f}, at 0 s {fit.zero_cost:.3f}; "
                                  f"channel {fit.channel})")
    print(f"{PROG}: clock offset {offset:+.2f} s {source}{how}: the track's clock is {track.clock}; "
          f"{joined.t_s.size} of {log.t_s.size} readings placed" +
          (f"; skipped {', '.join(f'{k} {v}' for k, v in rejected.items())}" if rejected else ""), file=sys.stderr)
    if args.json:
        json.dump({"offset_s": offset, "offset_source": source, "cost": None if fit is None else fit.cost,
                   "zero_offset_cost": None if fit is None else fit.zero_cost,
                   "channel_scored": None if fit is None else fit.channel, "joined": int(joined.t_s.size),
                   "readings": int(log.t_s.size), "rejected": rejected, "track_clock": track.clock,
                   "rssi_log": log.kind, "out": str(args.out) if joined.t_s.size else None}, sys.stdout)
        sys.stdout.write("\n")
    if not joined.t_s.size:
        print(f"{PROG}: no reading falls on the track: nothing written", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""`rssiloc simulate`: fly a scenario and send its MAVLink as ArduPlane + the onboard RSSI computer would.

Zenoh: consumes nothing; publishes the flight's ground truth (SimTruth) on `rssiloc/{vehicle}/truth` through an
AdvancedPublisher with a cache of 1, so a recorder or report started at any time gets it; declares
rssiloc/alive/simulator/{instance} once the flight is computed and the link is open.
Outputs: MAVLink on `--mavlink` (any pymavlink connection string),
optionally a tlog, the offline CSV contract, the truth JSON and the flight box as a GeoJSON fence.
With `--accept-commands` or `--guided-after S` it flies step by step (live.LiveFlight) paced at `--speed` and
reads the same link as ArduPilot would: SET_MODE, MAV_CMD_DO_SET_MODE, MISSION_ITEM_INT current=2,
MAV_CMD_DO_REPOSITION and MAV_CMD_DO_CHANGE_SPEED are obeyed and answered (autopilot_link.py); otherwise the whole
flight is computed first and sent as before.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from rssiloc.schemas import keys
from rssiloc.schemas.messages import T_NS_MAX
from rssiloc.services.runtime.bus.arg_types import positive, seed
from rssiloc.services.runtime.bus.service import Ready, add_common_args, service_main
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.mavlink.link import open_link
from rssiloc.services.simulator.api import iso_to_ns, simulate
from rssiloc.services.simulator.live import AIRFRAMES, with_airframe
from rssiloc.services.simulator.mavlink_out import SYSID, Encoders, identity, send
from rssiloc.services.simulator.scenarios import SCENARIOS, build, fence_geojson
from rssiloc.services.simulator.sensor_serial import SensorSerial, check_path
from rssiloc.services.simulator.worlds import FAMILIES

log = logging.getLogger("rssiloc.simulator")
MAX_DURATION_S = 7 * 86_400.0  # a week of flight; the whole flight is computed in memory before it is sent
MAX_SPEED = 1e6  # times real time; --max sends without pacing


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rssiloc simulate", description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="demo", choices=sorted(SCENARIOS), help="scenario name (default: demo)")
    p.add_argument("--world", choices=FAMILIES, default=None,
                   help="fly the scenario in a radio world drawn from this family for the seed (services/simulator/"
                        "worlds.py; default: the scenario's own channel)")
    p.add_argument("--seed", type=seed, default=0, help="random seed: targets, gusts, GPS error, channel (default 0)")
    p.add_argument("--duration", type=positive(MAX_DURATION_S), default=None, metavar="SIM_SECONDS",
                   help="fly at most this long; a longer duration repeats the survey (default: the whole plan)")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=positive(MAX_SPEED), default=1.0, metavar="X",
                      help="run X times real time (default 1)")
    pace.add_argument("--max", action="store_true", help="no pacing: send as fast as possible")
    p.add_argument("--mavlink", default="udpout:127.0.0.1:14550", metavar="CONN",
                   help="pymavlink connection string: udpout:HOST:PORT, tcp:HOST:PORT, /dev/ttyUSB0,57600 ... "
                        "(default udpout:127.0.0.1:14550)")
    p.add_argument("--tlog", type=Path, help="also write every frame to this tlog (8-byte BE UNIX µs + frame)")
    p.add_argument("--csv", type=Path, help="write the offline CSV time_s,lat,lon,alt_m,channel,rssi_dbm")
    p.add_argument("--truth", type=Path, help="write transmitters, beacon, channel parameters and plan as JSON")
    p.add_argument("--truth-only", action="store_true", help="write --truth/--csv and exit without sending")
    p.add_argument("--start-time", metavar="ISO8601", help="sim clock start (default 2024-05-01T09:00:00Z)")
    p.add_argument("--vehicle", default=f"v{SYSID}",
                   help=f"vehicle id of the truth key (default v{SYSID}: ingest's id for MAVLink system {SYSID})")
    p.add_argument("--onboard-sensor", action="store_true",
                   help="RSSI_SCAN without position (lat = lon = INT32_MAX): positions from GLOBAL_POSITION_INT")
    p.add_argument("--airframe", choices=AIRFRAMES, default=None,
                   help="fly the scenario with this airframe (default: the scenario's own; afar is a multirotor)")
    p.add_argument("--accept-commands", action="store_true",
                   help="fly step by step and obey the link as ArduPilot does: SET_MODE, DO_SET_MODE, "
                        "MISSION_ITEM_INT current=2, DO_REPOSITION, DO_CHANGE_SPEED (answered with ACKs)")
    p.add_argument("--guided-after", type=positive(MAX_DURATION_S), default=None, metavar="S",
                   help="the simulated pilot switches to GUIDED S sim seconds after take-off (implies "
                        "--accept-commands)")
    p.add_argument("--guided-until", type=positive(MAX_DURATION_S), default=None, metavar="S",
                   help="the simulated pilot takes the aircraft back out of GUIDED into LOITER S sim seconds after "
                        "take-off (implies --accept-commands)")
    p.add_argument("--write-fence", type=Path, metavar="FILE",
                   help="write the scenario's flight box as a GeoJSON Feature (Polygon, lon/lat) for the planner")
    p.add_argument("--follow", default=None, metavar="CONN",
                   help="be the radio world around a real autopilot on CONN (SITL SERIAL2: tcp:127.0.0.1:5763): hear "
                        "its positions and attitude, send RSSI_SCAN from this scenario's seeded world (follow.py)")
    p.add_argument("--follow-out", default=None, metavar="CONN",
                   help="with --follow: send RSSI_SCAN here instead (ingest's link, e.g. udpout:127.0.0.1:14550)")
    p.add_argument("--sensor-serial", type=Path, default=None, metavar="PTY",
                   help="write the sensor's lines ({channel},{rssi_dbm}) to this terminal instead of RSSI_SCAN "
                        "(a PATH that does not exist becomes a pseudo-terminal linked there): for rssiloc sensor")
    add_common_args(p)
    return p


def check(args: argparse.Namespace) -> None:
    """Every flag, before the session opens or a file is touched (ValueError: one line, exit 2)."""
    keys.truth(args.vehicle)  # ValueError for an id that is no key chunk
    if args.start_time:
        try:
            t0 = iso_to_ns(args.start_time)
        except (ValueError, OverflowError, OSError):
            raise ValueError(f"bad --start-time {args.start_time!r}: expected ISO 8601, e.g. "
                             "2024-05-01T09:00:00Z") from None
        if not 0 <= t0 <= T_NS_MAX - int(MAX_DURATION_S * 1e9):
            raise ValueError(f"--start-time {args.start_time!r} is outside 1970..2099")
    for flag in ("tlog", "csv", "truth", "write_fence"):
        path = getattr(args, flag)
        if path is None:
            continue
        if path.is_dir():
            raise ValueError(f"--{flag.replace('_', '-')} {path} is a directory")
        if not path.parent.is_dir():
            raise ValueError(f"--{flag.replace('_', '-')} {path}: no such directory {path.parent}")
    if args.sensor_serial is not None:
        check_path(args.sensor_serial)
    if args.follow_out is not None and args.follow is None:
        raise ValueError("--follow-out needs --follow CONN (the autopilot to follow)")
    if args.follow is not None:
        clash = [f"--{f.replace('_', '-')}" for f in ("accept_commands", "guided_after", "guided_until", "tlog", "csv",
                                                     "sensor_serial", "truth_only", "airframe")
                 if getattr(args, f) not in (None, False)]
        if clash:
            raise ValueError(f"--follow flies nothing itself: {', '.join(clash)} cannot go with it")
        if args.truth is not None and args.truth.exists():
            raise ValueError(f"--truth {args.truth} exists: choose another name (files are never overwritten)")
    if args.write_fence is not None and args.write_fence.exists():
        raise ValueError(f"--write-fence {args.write_fence} exists: choose another name (files are never overwritten)")
    if args.tlog is not None and args.tlog.exists():  # a tlog is a recording: never overwritten
        raise ValueError(f"--tlog {args.tlog} exists: choose another name (a recording is never overwritten)")


def run(bus: Bus, args: argparse.Namespace, stop: threading.Event, ready: Ready) -> int:
    t0 = iso_to_ns(args.start_time) if args.start_time else None
    scenario = with_airframe(build(args.scenario, args.seed, args.world), args.airframe)
    if args.write_fence:
        args.write_fence.write_text(json.dumps(fence_geojson(scenario), indent=1))
        log.info("wrote the %s flight box to %s", args.scenario, args.write_fence)
    if args.follow is not None:
        from rssiloc.services.simulator.follow import run_follow

        return run_follow(bus, args, scenario, stop, ready)
    if (args.accept_commands or args.guided_after is not None or args.guided_until is not None) \
            and not args.truth_only:
        from rssiloc.services.simulator.live_run import run_live

        return run_live(bus, args, scenario, t0, stop, ready)
    result = simulate(scenario, args.seed, args.duration, t0_ns=t0)
    if args.truth:
        args.truth.write_text(json.dumps(result.sim_truth.as_dict(), indent=1))
    if args.csv:
        rows = result.write_csv(args.csv)
        log.info("wrote %d CSV rows to %s", rows, args.csv)
    if args.truth_only:
        ready()
        return 0
    bus.publish(keys.truth(args.vehicle), result.sim_truth.message(args.vehicle))
    link = open_link(args.mavlink, source_system=SYSID, source_component=identity().autopilot_comp, input=False)
    with contextlib.ExitStack() as files:
        files.callback(link.close)
        tlog = files.enter_context(open(args.tlog, "xb")) if args.tlog else None
        write = link.write
        if args.sensor_serial is not None:
            sensor = SensorSerial(args.sensor_serial)
            files.callback(sensor.close)
            write = sensor.wrap(link.write)
        ready()
        stats = send(result, write, tlog, Encoders(link.mav), stop, None if args.max else args.speed,
                     args.onboard_sensor)
    log.info("%s seed %d: %d scans, %d frames (%d bytes), %.0f sim s in %.2f s wall%s", args.scenario, args.seed,
             stats.scans, stats.frames, stats.bytes, stats.sim_s, stats.wall_s, " (stopped)" if stats.stopped else "")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main("simulator", build_parser(), run, argv, check)


if __name__ == "__main__":
    sys.exit(main())

"""`rssiloc simulate --follow CONN`: the radio world around an autopilot this project did not write (ArduPilot SITL,
PX4 SITL, or a real flight controller on the bench): hears its GLOBAL_POSITION_INT, ATTITUDE, SYSTEM_TIME and
HEARTBEAT on CONN (asking for their rates, as ingest does), and sends RSSI_SCAN as the onboard sensor would
(component 191 of the autopilot's system, position filled) from the scenario's seeded world (radio_world.py).

ArduPilot drops message ids it does not know, so RSSI_SCAN cannot travel through the autopilot: send it to ingest
directly (`--follow-out udpout:HOST:PORT`) or through the MAVLink router both share. Reads are taken on a grid of
source time (the autopilot's clock) at the sensor's read rate, each at the position interpolated between the two
fixes that bracket it, so the readings follow the aircraft whatever SITL's speed-up. Truth: SimTruth on
rssiloc/{vehicle}/truth once the first fix is heard, and `--truth FILE` (the transmitters, the beacon, the world).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import threading
import time
from typing import Any

from rssiloc.schemas import keys
from rssiloc.schemas.messages import SimTruth
from rssiloc.services.runtime.bus.service import Ready
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.mavlink.clock import SourceClock
from rssiloc.services.runtime.mavlink.companion_link import MavlinkSide, Scan, SideConfig
from rssiloc.services.runtime.mavlink.fix_track import Fix, FixTrack, Miss
from rssiloc.services.simulator.radio_world import RadioWorld
from rssiloc.services.simulator.scenarios import Scenario
from rssiloc.services.simulator.truth import LinkTruth

log = logging.getLogger("rssiloc.simulator.follow")
POLL_S = 0.01  # longest wait for the link between looks at the track
STATUS_S = 5.0  # a log line with the counters this often (wall s)


RESTART_NS = 60 * 10**9  # the newest fix this far behind the read grid: the autopilot's clock started over


def links_truth(world: RadioWorld) -> list[LinkTruth]:
    """The targets, then the beacon, in degrees."""
    sc = world.scenario
    return [LinkTruth.of(link, world.frame) for link in (*sc.targets, sc.beacon)]


def truth_document(world: RadioWorld, seed: int, t0_ns: int, conn: str) -> dict[str, Any]:
    """The `--truth` JSON of a followed flight (the fields of simulate's that a followed flight has): what `rssiloc
    report --truth` and the benchmarks read."""
    sc, links = world.scenario, links_truth(world)
    return {"scenario": sc.name, "seed": seed, "t0_ns": t0_ns, "followed": conn,
            "home": {"lat": sc.home[0], "lon": sc.home[1], "alt_m": sc.home[2]},
            "transmitters": [t.as_dict() for t in links[:-1]], "beacon": links[-1].as_dict(),
            **({"world": sc.world.as_dict()} if sc.world is not None else {})}


def truth_message(world: RadioWorld, seed: int, t0_ns: int, vehicle: str) -> SimTruth:
    return SimTruth(t_ns=t0_ns, vehicle=vehicle, scenario=world.scenario.name, seed=seed,
                    transmitters=tuple(t.message() for t in links_truth(world)))


class Follower:
    """The read grid between the autopilot's fixes and the world (thin: the physics is RadioWorld's)."""

    def __init__(self, world: RadioWorld, side: MavlinkSide, track: FixTrack) -> None:
        self.world, self.side, self.track = world, side, track
        self.read_ns = round(1e9 / world.model.read_hz)
        self.next_ns: int | None = None
        self.start_ns: int | None = None  # the first fix's time: the followed flight's t0
        self.reads = self.scans = self.reads_without_position = 0

    def newest_fix_ns(self) -> int | None:
        newest = self.track.track.newest
        return None if newest is None else newest.t_ns

    def step(self) -> None:
        """Every read whose time the fixes now cover; the windows they close are sent."""
        if self.next_ns is None:
            self.next_ns = self.start_ns = self.newest_fix_ns()
            if self.next_ns is None:
                return
        while True:
            where = self.track.at(self.next_ns)
            if where is Miss.PENDING:
                newest = self.newest_fix_ns()
                if newest is not None and newest < self.next_ns - RESTART_NS:
                    self.next_ns = newest
                    continue
                return
            t_ns = self.next_ns
            self.next_ns += self.read_ns
            if not isinstance(where, Fix):
                # a gap in the fixes (or a fix dated far ahead): no reads there; on at the next fix, not read by read
                self.reads_without_position += 1
                resume = self.track.track.first_at_or_after(self.next_ns)
                if resume is not None:
                    self.next_ns = max(self.next_ns, resume)
                continue
            att = self.side.attitudes.at(t_ns)
            roll, pitch, yaw = (att.roll, att.pitch, att.yaw) if att is not None else (0.0, 0.0, 0.0)
            report = self.world.read(where.lat, where.lon, where.rel_alt_m, roll, pitch, yaw)
            self.reads += 1
            if report is None:
                continue
            values = tuple(None if not math.isfinite(v) else float(v) for v in report)
            self.side.send_scan(Scan(t_ns, values, self.world.per_window), where)
            self.scans += 1


def run_follow(bus: Bus, args: argparse.Namespace, scenario: Scenario, stop: threading.Event, ready: Ready) -> int:
    clock, track = SourceClock(), FixTrack()
    try:
        side = MavlinkSide(SideConfig(conn=args.follow, out_conn=args.follow_out, send_scans=True), bus.counters, clock,
                           track)
    except Exception as exc:  # pymavlink raises many kinds for a bad or busy connection
        log.error("cannot open --follow %s: %s", args.follow, exc)
        return 2
    world = RadioWorld(scenario, args.seed)
    follower = Follower(world, side, track)
    log.info("following %s: %s seed %d%s, %d transmitters; RSSI_SCAN to %s", args.follow, scenario.name, args.seed,
             f" in a {args.world} world" if args.world else "", len(scenario.targets), args.follow_out or args.follow)
    ready()
    truth_sent = False
    next_log = time.monotonic() + STATUS_S
    try:
        while not stop.is_set():
            side.poll()
            try:
                follower.step()
            except Exception as exc:  # nothing the autopilot sends stops the world: counted, logged, on
                bus.counters.reject("internal_error", f"{type(exc).__name__}: {exc}")
            side.heartbeat()
            if not truth_sent and follower.start_ns is not None:
                truth_sent = True
                if args.truth:
                    doc = truth_document(world, args.seed, follower.start_ns, args.follow)
                    args.truth.write_text(json.dumps(doc, indent=1))
                bus.publish(keys.truth(args.vehicle), truth_message(world, args.seed, follower.start_ns, args.vehicle))
            if time.monotonic() >= next_log:
                next_log = time.monotonic() + STATUS_S
                log.info("%d reads, %d scans sent, %d reads without a position; link: %s", follower.reads,
                         follower.scans, follower.reads_without_position, dict(sorted(bus.counters.snapshot().items())))
            stop.wait(POLL_S)
    finally:
        side.close()
        log.info("followed: %d reads, %d scans sent", follower.reads, follower.scans)
    return 0

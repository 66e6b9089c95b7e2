"""`rssiloc simulate --accept-commands | --guided-after S | --guided-until S`: a LiveFlight flown step by step,
paced at `--speed` times real time (`--max`: unpaced), its frames sent on the link and what arrives on that link
obeyed and answered.
Its counters (frames sent, scans, frames received, bad_frames, commands accepted / rejected, mode changes, link
errors) go out as ServiceStatus on `rssiloc/{vehicle}/status/simulator` every second and at the end.

Between two steps the loop drains what the link holds (non-blocking reads), so a command is flown from the next
step, within one physics step (0.1 s sim time) of arriving. A read error of the link is counted, never fatal.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import select
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, BinaryIO, cast

import numpy as np
from pymavlink import mavutil

from rssiloc import __version__
from rssiloc.schemas import keys
from rssiloc.schemas.messages import ServiceStatus
from rssiloc.services.runtime.bus.service import Ready, default_instance
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.mavlink import dialect as mavlink_dialect
from rssiloc.services.runtime.mavlink.link import open_link
from rssiloc.services.simulator.autopilot_link import AutopilotLink
from rssiloc.services.simulator.live import LiveFlight
from rssiloc.services.simulator.live_out import LiveFrames
from rssiloc.services.simulator.mavlink_out import SYSID, Encoders, identity, pack
from rssiloc.services.simulator.scenarios import Scenario

log = logging.getLogger("rssiloc.simulator")
MAX_READS_PER_STEP = 64  # datagrams / chunks drained between two steps (a flood cannot starve the flight)
STATUS_PERIOD_S = 1.0  # wall seconds between two ServiceStatus messages


class Reader:
    """Non-blocking reads of a pymavlink link. A TCP server's end of stream stops the reading (not the flight), so
    pymavlink does not report the same EOF ten times a second; a TCP client's (tcpin:) goes back to accepting."""

    def __init__(self, link: Any, counts: dict[str, int]) -> None:
        self.link, self.counts = link, counts
        self.stream_socket = isinstance(link, mavutil.mavtcp | mavutil.mavtcpin)
        self.closed = False

    def read(self) -> bytes:
        if self.closed:
            return b""
        port = getattr(self.link, "port", None)
        if self.stream_socket and port is not None:
            try:
                readable, _, _ = select.select([port], [], [], 0)
            except (OSError, ValueError):
                readable = []
            if not readable:
                return b""
        try:
            data = self.link.recv(4096)
        except OSError as exc:
            self.counts["link_errors"] = self.counts.get("link_errors", 0) + 1
            log.debug("link read failed: %s", exc)
            return b""
        if not data:
            if self.stream_socket and port is not None and isinstance(self.link, mavutil.mavtcpin):
                self.link.port.close()  # readable and nothing: the client left; accept the next one
                self.link.port = None
                self.link.fd = self.link.listen.fileno()
                log.warning("the link's client closed the stream: waiting for another")
            elif self.stream_socket and port is not None:  # readable and nothing: the peer closed its end
                self.closed = True
                log.warning("the link's peer closed the stream: no more commands can arrive")
            return b""
        return bytes(data) if isinstance(data, bytes | bytearray) else str(data).encode("latin-1")


def write_csv(path: Any, rows: list[tuple[float, ...]]) -> None:
    """The offline contract `time_s,lat,lon,alt_m,channel,rssi_dbm,roll_deg,pitch_deg,yaw_deg` of the samples."""
    arr = np.array(rows, dtype=float).reshape(-1, 9)
    np.savetxt(path, arr, fmt=["%.3f", "%.7f", "%.7f", "%.2f", "%d", "%.1f", "%.2f", "%.2f", "%.2f"], delimiter=",",
               header="time_s,lat,lon,alt_m,channel,rssi_dbm,roll_deg,pitch_deg,yaw_deg", comments="")


class Outbox:
    """Where the flight's frames go: `write` (the link, or the sensor's serial lines) and the tlog, each frame
    stamped there with the flight's time (8-byte BE UNIX us); counted, a failed write counted in `counts`."""

    def __init__(self, write: Callable[[bytes], Any], tlog: BinaryIO | None, lf: LiveFlight,
                 counts: dict[str, int]) -> None:
        self.write, self.tlog, self.lf, self.counts = write, tlog, lf, counts
        self.frames = self.bytes = 0

    def send(self, buf: bytes) -> None:
        try:
            self.write(buf)
        except OSError as exc:  # a peer gone away must not end the flight
            self.counts["write_errors"] = self.counts.get("write_errors", 0) + 1
            log.debug("link write failed: %s", exc)
        if self.tlog is not None:
            self.tlog.write(struct.pack(">Q", self.lf.t_ns // 1000) + buf)
        self.frames += 1
        self.bytes += len(buf)


@dataclass
class Flying:
    """A live run's moving parts: the flight, its frames, the link's reader and the autopilot's ear on it, where
    frames go, and the CSV rows kept (`keep_rows`: --csv)."""

    lf: LiveFlight
    frames: LiveFrames
    ear: AutopilotLink
    reader: Reader
    outbox: Outbox
    enc: Encoders
    datagram: bool  # one datagram holds whole frames; TCP and serial are streams
    keep_rows: bool
    rows: list[tuple[float, ...]] = field(default_factory=list)

    def fly(self, wall0: float, speed: float | None, stop: threading.Event, status: Callable[[], None]
            ) -> tuple[int, bool]:
        """Fly until the flight is over or `stop` is set, paced at `speed` times real time from the monotonic
        wall0 s (None: unpaced), `status` every STATUS_PERIOD_S; (steps flown, whether stopped)."""
        next_status = wall0
        step = 0
        while not self.lf.done:
            if time.monotonic() >= next_status:
                status()
                next_status += STATUS_PERIOD_S
            if speed is not None:
                delay = wall0 + step * self.lf.dt_s / speed - time.monotonic()
                if delay > 0 and stop.wait(delay):
                    return step, True
            elif stop.is_set():
                return step, True
            self.drain()
            self.step()
            step += 1
        return step, False

    def drain(self) -> None:
        """Obey and answer what the link holds now, at most MAX_READS_PER_STEP reads."""
        for _ in range(MAX_READS_PER_STEP):
            data = self.reader.read()
            if not data:
                break
            for reply in self.ear.receive(data, self.datagram):
                self.outbox.send(pack(self.enc.autopilot, reply))

    def step(self) -> None:
        """One physics step: its frames sent, its samples kept as CSV rows."""
        out = self.lf.step()
        self.ear.t_ns = out.t_ns
        for buf in self.frames.of(out):
            self.outbox.send(buf)
        if self.keep_rows:
            for smp in out.samples:
                self.rows.append((smp.t_ns / 1e9, smp.lat, smp.lon, smp.rel_alt_m, smp.channel, smp.rssi_dbm,
                                  smp.roll_deg or 0.0, smp.pitch_deg or 0.0, smp.yaw_deg or 0.0))


def frame_writer(args: argparse.Namespace, link: Any, files: contextlib.ExitStack) -> Callable[[bytes], Any]:
    """The link's write; with --sensor-serial, RSSI_SCAN goes out as the microcontroller's serial lines instead."""
    if getattr(args, "sensor_serial", None) is None:
        return cast(Callable[[bytes], Any], link.write)
    from rssiloc.services.simulator.sensor_serial import SensorSerial

    sensor = SensorSerial(args.sensor_serial)
    files.callback(sensor.close)
    return sensor.wrap(link.write)


def run_live(bus: Bus, args: argparse.Namespace, scenario: Scenario, t0_ns: int | None, stop: threading.Event,
             ready: Ready) -> int:
    lf = LiveFlight(scenario, args.seed, guided_after_s=args.guided_after, vehicle=args.vehicle,
                    duration_s=args.duration, t0_ns=t0_ns, guided_until_s=args.guided_until)
    bus.publish(keys.truth(args.vehicle), lf.truth)
    link = open_link(args.mavlink, source_system=SYSID, source_component=identity().autopilot_comp, input=False)
    enc = Encoders(link.mav)
    frames = LiveFrames(lf, enc, args.onboard_sensor)
    ear = AutopilotLink(lf, mavlink_dialect.load(), SYSID, enc.ids.autopilot_comp)
    counts: dict[str, int] = {}
    reader = Reader(link, counts)
    speed = None if args.max else float(args.speed)
    with contextlib.ExitStack() as files:
        files.callback(link.close)
        tlog = files.enter_context(open(args.tlog, "xb")) if args.tlog else None
        outbox = Outbox(frame_writer(args, link, files), tlog, lf, counts)
        flying = Flying(lf, frames, ear, reader, outbox, enc, isinstance(link, mavutil.mavudp), bool(args.csv))
        instance = args.instance or default_instance()

        def status() -> None:
            snap = {"frames_sent": outbox.frames, "scans": frames.scans, **counts, **ear.counts}
            bus.publish(keys.status(args.vehicle, "simulator"),
                        ServiceStatus(lf.t_ns, args.vehicle, "simulator", instance, snap, __version__))

        ready()
        wall0 = time.monotonic()
        step, stopped = flying.fly(wall0, speed, stop, status)
        status()
    if args.truth:
        args.truth.write_text(json.dumps(lf.simulation_truth().as_dict(), indent=1))
    if args.csv:
        write_csv(args.csv, flying.rows)
        log.info("wrote %d CSV rows to %s", len(flying.rows), args.csv)
    counts.update(ear.counts)
    log.info("%s seed %d (live, %s): %d scans, %d frames (%d bytes), %.0f sim s in %.2f s wall%s; link: %s",
             args.scenario, args.seed, lf.airframe, frames.scans, outbox.frames, outbox.bytes, step * lf.dt_s,
             time.monotonic() - wall0, " (stopped)" if stopped else "",
             ", ".join(f"{k} {v}" for k, v in sorted(counts.items())) or "nothing received")
    return 0

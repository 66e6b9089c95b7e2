"""The ingest link: one MAVLink connection and the parts it feeds. Each message read passes the autopilot's address
pin, tells the ground-station report and the stream requests what was heard, is decoded, handed to the commander
and published; the link's own frames (stream requests, reports, commands) go out on the same connection."""

from __future__ import annotations

import argparse
import logging
import time
from typing import Any

from rssiloc.schemas import keys
from rssiloc.schemas.messages import AutopilotState, Estimate
from rssiloc.services.ingest.autopilot import is_autopilot
from rssiloc.services.ingest.commander import Commander
from rssiloc.services.ingest.commands import CommandBook
from rssiloc.services.ingest.decoder import Decoder, Output
from rssiloc.services.ingest.gate import Gate
from rssiloc.services.ingest.gcs_sender import GcsSender, LockedWriter
from rssiloc.services.ingest.packer import Packer
from rssiloc.services.ingest.pinning import AddressPins
from rssiloc.services.ingest.publisher import Publisher
from rssiloc.services.ingest.reader import MessageReader
from rssiloc.services.runtime.bus.counters import Counters
from rssiloc.services.runtime.bus.service import default_instance
from rssiloc.services.runtime.bus.zenoh_bus import Bus
from rssiloc.services.runtime.mavlink.stream_requests import StreamRequests

log = logging.getLogger("rssiloc.ingest")


class Link:
    """The parts one connection (`source`, from sources.open_source) feeds, and the turn of reading it.

    `secret` is the MAVLink signing secret (None: an unsigned link); `args` are the parsed and checked flags."""

    def __init__(self, bus: Bus, args: argparse.Namespace, source: Any, reader: MessageReader, decoder: Decoder,
                 secret: bytes | None) -> None:
        self.bus, self.args, self.source, self.reader, self.decoder = bus, args, source, reader, decoder
        self.counters = bus.counters  # the link's: framing, CRC, signing; the decoder counts per vehicle
        is_file = args.mavlink.lower().endswith(".tlog")
        self.pub = Publisher(bus, args.cache, args.instance or default_instance(), args.vehicle)
        # the commander, the stream requests and the ground-station report share the link (a .tlog is read only)
        self.write = LockedWriter(getattr(source, "write", None) or read_only)
        self.streams = StreamRequests(enabled=not (args.no_stream_requests or is_file))
        self.packer = Packer(args.command_source, secret)  # ingest's own frames, signed on a signed link
        self.autopilot_at: dict[int, Any] = {}  # sysid -> where its heartbeat came from (a UDP link's peer)
        self.gcs = self._gcs_sender() if args.gcs_report != "off" and not is_file else None
        log.info("reading %s%s", args.mavlink, " (signed frames required)" if secret is not None else "")
        self.commander = self._commander(secret) if args.accept_commands else None
        if self.commander is None:
            log.info("commands: off (no --accept-commands): no command is ever sent on the link")
        # with signing on, every frame decoded carries a verified signature (unsigned ones are dropped): a signed
        # heartbeat may move the autopilot's address, an unsigned one never reaches here
        self.pins = AddressPins(args.autopilot_address, args.autopilot_may_move or secret is not None) \
            if args.accept_commands else None
        self.generation = source.generation
        self.created = 0  # the decoder's count of vehicles created when the commander last watched them
        self.said_missing: list[str] = []

    def _gcs_sender(self) -> GcsSender:
        """The estimates on the bus, reported on the link for stock ground stations (gcs_sender.py)."""
        args = self.args
        gcs = GcsSender(self.write, args.gcs_report, args.gcs_report_site, self.packer, self.counters)
        self.bus.subscribe(keys.estimate_all(args.vehicle or "*"), Estimate, gcs.on_estimate)
        log.info("estimates to the ground station: %s", args.gcs_report)
        return gcs

    def _commander(self, secret: bytes | None) -> Commander:
        """The commander (--accept-commands), started, each command gated by the envelope (gate.py)."""
        args, decoder = self.args, self.decoder
        gate_ = Gate(args.envelope, args.command_rate_hz, args.command_burst, args.command_max_age_s,
                     args.command_secret)
        book = CommandBook(args.goto_style, args.command_source, args.command_ack_timeout_s, args.command_max_age_s,
                           gate=gate_, fix_of=decoder.fixes.get)
        commander = Commander(self.bus, self.write, decoder.clocks.get, book, args.command_source, secret, self.packer)
        commander.start()
        if args.vehicle:
            commander.watch([args.vehicle])
        log.info("commands: on (%s from %d:%d, ack timeout %g s, max age %g s%s); envelope: fence %s, %g-%g m above "
                 "home, %s, at most %g/s (burst %d), %s", args.goto_style, *args.command_source,
                 args.command_ack_timeout_s, args.command_max_age_s, ", signed" if secret is not None else "",
                 args.fence, args.alt_min_m, args.alt_max_m, args.airframe or "airframe by MAV_TYPE",
                 args.command_rate_hz, args.command_burst, "signed by the planner's key" if args.command_secret else
                 "UNSIGNED commands taken (--insecure-commands)")
        if args.command_secret is None:
            log.warning("--insecure-commands: any session on the bus may command the aircraft (within the envelope)")
        return commander

    def read(self, timeout_s: float) -> bool:
        """One read of the connection (waiting at most `timeout_s`) and all it brings; False at the end of a .tlog."""
        source = self.source
        chunks = source.read(timeout_s)
        if chunks is None:
            return False
        if source.generation != self.generation:  # the link was reopened: a stream's pending tail is stale
            self.generation = source.generation
            self.reader.framer.reset()
        batches = self._batches(chunks)
        senders = getattr(source, "senders", None)
        for i, msgs in enumerate(batches):
            sender = senders[i] if senders and i < len(senders) else None
            for msg in msgs:
                self.on_message(msg, sender)
        request_streams(self.streams, self.packer, self.write, self.autopilot_at, self.counters)
        if self.commander is not None and self.decoder.created != self.created:
            self.created = self.decoder.created
            self.commander.watch(self.decoder.vehicle_ids)
        return True

    def _batches(self, chunks: list[bytes]) -> list[list[Any]]:
        """The messages of each chunk read: a datagram or a .tlog record is a unit, a stream's bytes are fed on."""
        if self.source.units:
            return [self.reader.unit(c) for c in chunks]
        if chunks:
            return [self.reader.feed(c) for c in chunks]
        return [self.reader.flush()]  # a quiet stream: a false start byte must not hold back the frames behind it

    def on_message(self, msg: Any, sender: Any) -> None:
        """One decoded message from `sender` (a UDP datagram's address, else None)."""
        if self.pins is not None and not pinned(self.pins, msg, sender, self.counters):
            return
        if self.gcs is not None:
            self.gcs.heard(msg, sender)
        self.streams.on_message(msg, time.monotonic())
        if sender is not None and msg.get_type() == "HEARTBEAT" and is_autopilot(
                msg.get_srcComponent(), int(msg.type), int(msg.autopilot)):
            self.autopilot_at[msg.get_srcSystem()] = sender  # not a companion's (the sensor's) heartbeat
        outs = self.decoder.on_message(msg)  # never raises: a bad message is a counted rejection
        if self.commander is not None and self.pins is not None:
            hand_over(self.commander, msg, outs, self.pins)
        if outs:
            try:
                self.pub.outputs(outs)
            except Exception as exc:
                self.counters.reject("internal_error", f"publishing: {type(exc).__name__}: {exc}")

    def status(self) -> None:
        """The periodic status, with the autopilot streams that are still missing (a change is logged)."""
        missing = self.streams.missing(time.monotonic())
        if missing != self.said_missing:
            log.info("autopilot streams missing: %s", ", ".join(missing) or "none")
            self.said_missing = missing
        self.pub.status(self.decoder, self.commander, {f"stream_missing_{name}": 1 for name in missing})

    def close(self) -> None:
        """Stop the commander, publish what the decoder still holds and the last status, close the connection."""
        if self.commander is not None:
            self.commander.stop()
        self.pub.outputs(self.decoder.finish())
        self.pub.status(self.decoder, self.commander)
        self.source.close()
        log.info("counters at exit: link %s, decoder %s", dict(sorted(self.counters.snapshot().items())),
                 dict(sorted(self.decoder.counters.snapshot().items())))


def read_only(_data: bytes, _address: Any = None) -> None:
    raise OSError("a .tlog file is read, never written")


def request_streams(streams: StreamRequests, packer: Packer, write: LockedWriter, at: dict[int, Any],
                    counters: Counters) -> None:
    """Send the stream requests that are due (runtime/mavlink/stream_requests.py); a link that cannot take them is
    counted, never fatal."""
    for (sysid, _compid), name, fields in streams.due(time.monotonic()):
        try:
            write(packer.encode(name, fields), at.get(sysid))
            counters.add("stream_requests")
        except Exception as exc:
            counters.add("stream_request_errors")
            log.debug("stream request: %s: %s", type(exc).__name__, exc)


def pinned(pins: AddressPins, msg: Any, sender: Any, counters: Counters) -> bool:
    """Whether `msg` from `sender` passes the autopilot's address pin (pinning.py); a dropped one is counted."""
    try:
        moves = pins.moves
        why = pins.admit(msg, sender)
    except Exception as exc:  # a message without the fields its type promises: not the autopilot's to steer with
        counters.reject("internal_error", f"address pin: {type(exc).__name__}: {exc}")
        return False
    if why is not None:
        counters.reject(why, f"{msg.get_type()} of {msg.get_srcSystem()}/{msg.get_srcComponent()} from {sender}, "
                             f"not the autopilot's pinned address")
        return False
    if pins.moves != moves:
        counters.add("autopilot_moves")
        log.warning("autopilot %d/%d moved: now heard at, and commanded on, %s (a signed link or "
                    "--autopilot-may-move)", msg.get_srcSystem(), msg.get_srcComponent(), sender)
    return True


def hand_over(commander: Commander, msg: Any, outs: list[Output], pins: AddressPins) -> None:
    """What the commander needs from one decoded message: the autopilot's state and address, or an answer. Only
    appends to its queue: the reader never waits on the link."""
    try:
        kind = msg.get_type()
        if kind in ("MISSION_ACK", "COMMAND_ACK"):
            commander.heard_answer(msg.get_srcSystem(), msg.get_srcComponent(), msg)
        elif kind == "HEARTBEAT":
            for _key, out in outs:
                if isinstance(out, AutopilotState):
                    sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
                    commander.heard_autopilot(out.vehicle, sysid, compid, pins.send_to(sysid, compid), out)
    except Exception as exc:  # never let the command path cost the reader a frame
        commander.bus.counters.reject("internal_error", f"commander hand-over: {type(exc).__name__}: {exc}")

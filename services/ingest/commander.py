"""`rssiloc ingest --accept-commands`: GuidanceCommands from the bus -> MAVLink frames on the autopilot's link, and the
autopilot's answers -> GuidanceAcks on the bus.

Entry: `Commander` (one thread of its own). Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from typing import Any

from rssiloc.schemas import keys
from rssiloc.schemas.messages import AutopilotState, GuidanceCommand
from rssiloc.services.ingest import commands
from rssiloc.services.ingest.commands import Action, CommandBook, Publish, Send
from rssiloc.services.ingest.packer import Packer
from rssiloc.services.runtime.bus.zenoh_bus import Bus

log = logging.getLogger("rssiloc.ingest.commander")

MAX_EVENTS = 10_000  # a flood of commands waits here; past it the oldest is dropped (counted), never the reader


class Commander:
    """The command thread. `write(data, address)` is the link's writer (raises OSError); `clock(vid)` the decoder's
    (newest source time ns, home AMSL m) of a vehicle, or None."""

    def __init__(self, bus: Bus, write: Callable[[bytes, Any], None], clock: commands.Clock, book: CommandBook,
                 source_ids: tuple[int, int], signing_key: bytes | None = None, packer: Packer | None = None) -> None:
        self.bus = bus
        self._write = write
        self._clock = clock
        self.book = book
        self._packer = packer if packer is not None else Packer(source_ids, signing_key)
        book.mod = self._packer.mod
        self._mav = self._packer.mav
        self._cond = threading.Condition()
        self._events: deque[tuple[str, Any]] = deque()
        self._lock = threading.Lock()  # the book: the thread changes it, the status reads its counters
        # vehicle -> its command subscriber, least recently heard first: a full table evicts the idle longest, so a
        # vehicle heard after MAX_VEHICLES others (strangers' one-frame ids included) is still served
        self._subscribed: OrderedDict[str, Any] = OrderedDict()
        self._stop = False
        self.dropped_events = 0
        self.frames_sent = 0
        self._thread = threading.Thread(target=self._run, name="ingest-commander", daemon=True)

    # -- called from other threads: never wait on the link ------------------------------------------------------
    def _post(self, kind: str, item: Any) -> None:
        with self._cond:
            if len(self._events) >= MAX_EVENTS:
                self._events.popleft()
                self.dropped_events += 1
            self._events.append((kind, item))
            self._cond.notify()

    def heard_autopilot(self, vid: str, sysid: int, compid: int, address: Any, state: AutopilotState) -> None:
        self._post("autopilot", (vid, sysid, compid, address, state, time.monotonic()))

    def heard_answer(self, sysid: int, compid: int, msg: Any) -> None:
        self._post("answer", (sysid, compid, msg))

    def watch(self, vids: list[str]) -> None:
        """Subscribe the commands of these vehicles (those not yet subscribed)."""
        self._post("watch", list(vids))

    def on_command(self, _key: str, cmd: GuidanceCommand) -> None:
        self._post("command", cmd)

    def counters(self, vid: str) -> dict[str, int]:
        with self._lock:
            return self.book.counters(vid)

    def shared_counters(self) -> dict[str, int]:
        with self._lock:
            out = dict(self.book.shared)
        if self.dropped_events:
            out["command_events_dropped"] = self.dropped_events
        return out

    @property
    def vehicle_ids(self) -> list[str]:
        with self._lock:
            return self.book.vehicle_ids

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify()
        self._thread.join(timeout_s)

    # -- the thread ---------------------------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._events and not self._stop:
                    deadline = self.book.next_deadline()
                    wait = None if deadline is None else deadline - time.monotonic()
                    if wait is not None and wait <= 0:
                        break
                    self._cond.wait(wait)
                events = list(self._events)
                self._events.clear()
                stopping = self._stop
            for kind, item in events:
                try:
                    self._handle(kind, item)
                except Exception as exc:  # one bad event must not kill the thread that every command needs
                    self.bus.counters.reject("internal_error", f"commander {kind}: {type(exc).__name__}: {exc}")
            try:
                with self._lock:
                    actions = self.book.expire(time.monotonic(), self._clock)
                self._do(actions)
                if stopping:
                    with self._lock:
                        actions = self.book.stop(self._clock)
                    self._do(actions)
                    return
            except Exception as exc:
                self.bus.counters.reject("internal_error", f"commander: {type(exc).__name__}: {exc}")
                if stopping:
                    return

    def _handle(self, kind: str, item: Any) -> None:
        now = time.monotonic()
        if kind == "autopilot":
            vid, sysid, compid, address, state, heard = item
            with self._lock:
                self.book.autopilot(vid, sysid, compid, address, state, heard)
            self._subscribe(vid, heard=True)
        elif kind == "answer":
            sysid, compid, msg = item
            with self._lock:
                actions = self.book.answer(sysid, compid, msg, now, self._clock)
            self._do(actions)
        elif kind == "watch":
            for vid in item:
                self._subscribe(vid)
        elif kind == "command":
            with self._lock:
                actions = self.book.command(item, now, self._clock)
            log.info("command %s seq %d -> %s", item.vehicle, item.seq,
                     "sent" if any(isinstance(a, Send) for a in actions) else
                     "refused" if actions else "waiting for the previous one's answer")
            self._do(actions)

    def _subscribe(self, vid: str, heard: bool = False) -> None:
        """Subscribe `vid`'s commands (an autopilot's heartbeat, `heard`, also marks it recently heard); when the
        table is full the least recently heard vehicle without a command in flight is unsubscribed."""
        if vid in self._subscribed:
            if heard:
                self._subscribed.move_to_end(vid)
            return
        if len(self._subscribed) >= commands.MAX_VEHICLES:
            with self._lock:
                busy = set(self.book.outstanding())
            idle = next((v for v in self._subscribed if v not in busy), None)
            if idle is None:
                self.bus.counters.add("command_vehicles_full")
                return
            try:
                self._subscribed.pop(idle).undeclare()
            except Exception as exc:  # a session closing under it: the entry is gone either way
                log.debug("unsubscribing %s: %s", idle, exc)
            self.bus.counters.add("evicted_command_vehicles")
            log.info("commands of %s no longer accepted (idle longest; %d vehicles at most)", idle,
                     commands.MAX_VEHICLES)
        self._subscribed[vid] = self.bus.subscribe(keys.guidance_command(vid), GuidanceCommand, self.on_command)
        with self._lock:
            self.book.track(vid)
        log.info("accepting commands on %s", keys.guidance_command(vid))

    def _do(self, actions: list[Action]) -> None:
        todo = deque(actions)
        while todo:
            action = todo.popleft()
            if isinstance(action, Publish):
                ack = action.ack
                log.info("ack %s seq %d: %s%s", ack.vehicle, ack.seq, ack.result, f" ({ack.detail})" if ack.detail
                         else "")
                try:
                    self.bus.publish(keys.guidance_ack(ack.vehicle), ack)
                except Exception as exc:
                    self.bus.counters.reject("internal_error", f"publishing an ack: {type(exc).__name__}: {exc}")
                continue
            try:  # every frame packed before the first is written: a value that cannot be packed sends nothing
                frames = [self._pack(msg) for msg in action.messages]
            except Exception as exc:  # the gate bounds every number; this is the last line, and it acks too
                self._failed(action, todo, f"cannot pack: {type(exc).__name__}: {exc}", "unpackable")
                continue
            try:
                for frame in frames:
                    self._write(frame, action.address)
                    self.frames_sent += 1
            except OSError as exc:
                self._failed(action, todo, f"link: {exc}", "link_error")

    def _failed(self, action: Send, todo: deque[Action], detail: str, reason: str) -> None:
        log.warning("command %s seq %d not sent: %s", action.vehicle, action.seq, detail)
        with self._lock:
            todo.extend(self.book.send_failed(action.vehicle, action.seq, detail, time.monotonic(), self._clock,
                                              reason))

    def _pack(self, msg: Any) -> bytes:
        return self._packer.pack(msg)

"""Which guidance commands ingest sends, which it refuses, and how each one ends (no I/O, no threads, no clock of its
own: the caller passes the monotonic time `now` and each vehicle's source clock). The rules, reason by reason, are
docs/ARCHITECTURE.md's "Ingest's command gate".
"""

from __future__ import annotations

from collections import Counter, OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rssiloc.schemas.messages import AutopilotState, GuidanceAck, GuidanceCommand
from rssiloc.services.ingest import goto
from rssiloc.services.ingest.autopilot import FIXED_WING_TYPES
from rssiloc.services.ingest.gate import Gate

ACK_TIMEOUT_S = 3.0  # ArduPilot answers within a loop (ms); a 57600 baud radio's round trip is well under 1 s
MAX_AGE_S = 5.0
MAX_AHEAD_S = 30.0
SILENT_S = 5.0
MAX_VEHICLES = 64  # as the decoder's MAX_SYSTEMS: per-vehicle state stays bounded
MAV_MISSION_ACCEPTED = 0
MAV_RESULT_ACCEPTED, MAV_RESULT_IN_PROGRESS = 0, 5
COUNTED = ("commands_received", "commands_sent", "commands_acked", "commands_rejected", "commands_timeout",
           "commands_refused")

Clock = Callable[[str], "tuple[int, float | None] | None"]  # vid -> (newest source time ns, home AMSL m)
FixOf = Callable[[str], "tuple[int, float, float] | None"]  # vid -> its newest fix (t_ns, lat, lon degrees)


@dataclass(frozen=True, slots=True)
class Send:
    """Send `messages` (unpacked pymavlink messages, in order) to `address` (UDP; None on a stream)."""

    vehicle: str
    seq: int
    messages: list[Any]
    address: Any


@dataclass(frozen=True, slots=True)
class Publish:
    """Publish this ack."""

    ack: GuidanceAck


Action = Send | Publish


@dataclass(slots=True)
class _Autopilot:
    sysid: int
    compid: int
    address: Any
    state: AutopilotState
    heard: float  # monotonic s


@dataclass(slots=True)
class _Pending:
    cmd: GuidanceCommand
    deadline: float
    speed_note: str | None = None


@dataclass(slots=True)
class _Vehicle:
    autopilot: _Autopilot | None = None
    pending: _Pending | None = None
    waiting: GuidanceCommand | None = None
    counts: Counter[str] = field(default_factory=Counter)


class CommandBook:
    """The command state of every vehicle; every method returns the actions for the caller to carry out."""

    def __init__(self, style: str = goto.MISSION_ITEM, source_ids: tuple[int, int] = (255, 190),
                 ack_timeout_s: float = ACK_TIMEOUT_S, max_age_s: float = MAX_AGE_S, mod: Any = None,
                 gate: Gate | None = None, fix_of: FixOf | None = None) -> None:
        if style not in goto.STYLES:
            raise ValueError(f"goto style {style!r}: expected one of {', '.join(goto.STYLES)}")
        self.style = style
        self.command_name = style  # the GuidanceAck's `command`
        self.source_ids = source_ids
        self.ack_timeout_s = ack_timeout_s
        self.max_age_ns = int(max_age_s * 1e9)
        self.mod = mod
        self.gate = gate
        self.fix_of = fix_of
        self._vehicles: OrderedDict[str, _Vehicle] = OrderedDict()
        self.shared: Counter[str] = Counter()  # what belongs to no vehicle (acks from no known autopilot)

    # -- state --------------------------------------------------------------------------------------------------
    def _vehicle(self, vid: str) -> _Vehicle:
        v = self._vehicles.get(vid)
        if v is None:
            if len(self._vehicles) >= MAX_VEHICLES:
                self._vehicles.popitem(last=False)
            v = self._vehicles[vid] = _Vehicle()
            for name in COUNTED:  # in the status from the start: 0 is news too
                v.counts[name] = 0
        else:
            self._vehicles.move_to_end(vid)
        return v

    def track(self, vid: str) -> None:
        """Count this vehicle's commands from now on (its counters appear in the status at 0)."""
        self._vehicle(vid)

    @property
    def vehicle_ids(self) -> list[str]:
        return list(self._vehicles)

    def counters(self, vid: str) -> dict[str, int]:
        v = self._vehicles.get(vid)
        return dict(v.counts) if v is not None else {}

    def outstanding(self) -> list[str]:
        return [vid for vid, v in self._vehicles.items() if v.pending is not None]

    def next_deadline(self) -> float | None:
        deadlines = [v.pending.deadline for v in self._vehicles.values() if v.pending is not None]
        return min(deadlines) if deadlines else None

    # -- inputs -------------------------------------------------------------------------------------------------
    def autopilot(self, vid: str, sysid: int, compid: int, address: Any, state: AutopilotState,
                  now: float) -> None:
        """The vehicle's autopilot sent a heartbeat (from `address` on UDP)."""
        self._vehicle(vid).autopilot = _Autopilot(sysid, compid, address, state, now)

    def command(self, cmd: GuidanceCommand, now: float, clock: Clock) -> list[Action]:
        v = self._vehicle(cmd.vehicle)
        v.counts["commands_received"] += 1
        if self.gate is not None:
            known = clock(cmd.vehicle)
            refusal = self.gate.admit(cmd, known[0] if known is not None else None)
            if refusal is not None:
                return [self._refuse(v, cmd, refusal.reason, refusal.detail, clock)]
        if v.pending is not None:  # one outstanding at a time: this one waits, replacing any older waiting one
            out: list[Action] = []
            if v.waiting is not None:
                out.append(self._refuse(v, v.waiting, "superseded", f"superseded by seq {cmd.seq}", clock))
            v.waiting = cmd
            return out
        return self._try(v, cmd, now, clock)

    def answer(self, sysid: int, compid: int, msg: Any, now: float, clock: Clock) -> list[Action]:
        """A MISSION_ACK or COMMAND_ACK (pymavlink message) from system/component `sysid`/`compid`."""
        found = self._from_autopilot(sysid, compid)
        if found is None:
            self.shared["acks_unmatched"] += 1
            return []
        vid, v = found
        if int(getattr(msg, "target_system", 0)) not in (0, self.source_ids[0]) or \
                int(getattr(msg, "target_component", 0)) not in (0, self.source_ids[1]):
            v.counts["acks_not_ours"] += 1  # an answer to another ground station on the same link
            return []
        kind = msg.get_type()
        p = v.pending
        if kind == "COMMAND_ACK" and int(msg.command) == goto.MAV_CMD_DO_CHANGE_SPEED:
            ok = int(msg.result) == MAV_RESULT_ACCEPTED
            v.counts["speed_acked" if ok else "speed_rejected"] += 1
            if p is not None:
                p.speed_note = f"speed {'accepted' if ok else 'refused'} (MAV_RESULT {int(msg.result)})"
            return []
        if p is None:
            v.counts["acks_unmatched"] += 1
            return []
        if kind == "MISSION_ACK" and self.style == goto.MISSION_ITEM and \
                int(getattr(msg, "mission_type", 0)) == goto.MISSION_TYPE_MISSION:
            code = int(msg.type)
            accepted = code == MAV_MISSION_ACCEPTED
        elif kind == "COMMAND_ACK" and self.style == goto.REPOSITION and \
                int(msg.command) == goto.MAV_CMD_DO_REPOSITION:
            code = int(msg.result)
            if code == MAV_RESULT_IN_PROGRESS:
                return []
            accepted = code == MAV_RESULT_ACCEPTED
        else:
            v.counts["acks_unmatched"] += 1
            return []
        v.counts["commands_acked" if accepted else "commands_rejected"] += 1
        result = "accepted" if accepted else "rejected"
        return self._end(vid, v, result, code, p.speed_note, now, clock)

    def expire(self, now: float, clock: Clock) -> list[Action]:
        """Time out every outstanding command whose deadline has passed."""
        out: list[Action] = []
        for vid, v in list(self._vehicles.items()):
            p = v.pending
            if p is not None and now >= p.deadline:
                v.counts["commands_timeout"] += 1
                detail = f"no answer within {self.ack_timeout_s:g} s"
                out += self._end(vid, v, "timeout", None, f"{detail}; {p.speed_note}" if p.speed_note else detail,
                                 now, clock)
        return out

    def send_failed(self, vid: str, seq: int, detail: str, now: float, clock: Clock,
                    reason: str = "link_error") -> list[Action]:
        """Packing or writing the command's frames failed: it was not sent after all."""
        v = self._vehicles.get(vid)
        if v is None or v.pending is None or v.pending.cmd.seq != seq:
            return []
        cmd = v.pending.cmd
        v.pending = None
        v.counts["commands_sent"] -= 1
        return [self._refuse(v, cmd, reason, detail, clock), *self._release(vid, v, now, clock)]

    def stop(self, clock: Clock) -> list[Action]:
        """Ingest is stopping: what is outstanding ends as `timeout`, what waits as `not-sent`."""
        out: list[Action] = []
        for vid, v in self._vehicles.items():
            if v.pending is not None:
                v.counts["commands_timeout"] += 1
                out.append(self._ack(vid, v.pending.cmd, "timeout", None, "ingest stopped before an answer", clock))
                v.pending = None
            if v.waiting is not None:
                out.append(self._refuse(v, v.waiting, "stopping", "ingest stopped", clock))
                v.waiting = None
        return out

    # -- the rules ----------------------------------------------------------------------------------------------
    def _why_not(self, v: _Vehicle, cmd: GuidanceCommand, now: float,
                 clock: Clock) -> tuple[str, str] | tuple[None, float | None]:
        ap = v.autopilot
        if ap is None:
            return "no_autopilot", f"no autopilot heartbeat from {cmd.vehicle} yet"
        if now - ap.heard > SILENT_S:
            return "autopilot_silent", f"no autopilot heartbeat for {now - ap.heard:.1f} s"
        if not ap.state.guided:
            return "not_guided", f"autopilot in {ap.state.mode} (custom_mode {ap.state.custom_mode}), not guided"
        known = clock(cmd.vehicle)
        if known is None:
            return "no_clock", f"no source time of {cmd.vehicle} yet"
        newest, home = known
        if cmd.t_ns < newest - self.max_age_ns:
            return "stale", f"command {(newest - cmd.t_ns) / 1e9:.1f} s older than the newest data"
        if cmd.t_ns > newest + int(MAX_AHEAD_S * 1e9):
            return "ahead", f"command {(cmd.t_ns - newest) / 1e9:.1f} s ahead of the newest data"
        if self.style == goto.REPOSITION and home is None:
            return "no_home", "home's altitude above mean sea level is not known yet (no GLOBAL_POSITION_INT)"
        if self.gate is not None:
            here = self.fix_of(cmd.vehicle) if self.fix_of is not None else None
            refusal = self.gate.check(cmd, here, newest, ap.state.vehicle_type in FIXED_WING_TYPES)
            if refusal is not None:
                return refusal.reason, refusal.detail
        return None, home

    def _try(self, v: _Vehicle, cmd: GuidanceCommand, now: float, clock: Clock) -> list[Action]:
        reason, why = self._why_not(v, cmd, now, clock)
        if reason is not None:
            return [self._refuse(v, cmd, reason, str(why), clock)]
        ap = v.autopilot
        assert ap is not None
        to = goto.Target(ap.sysid, ap.compid, ap.state.vehicle_type in FIXED_WING_TYPES)
        home = why if isinstance(why, float) else None
        msgs = goto.messages(self.mod, cmd, to, self.style, home)
        v.pending = _Pending(cmd, now + self.ack_timeout_s)
        v.counts["commands_sent"] += 1
        if cmd.speed_mps is not None and self.style == goto.MISSION_ITEM:
            v.counts["speed_sent"] += 1
        return [Send(cmd.vehicle, cmd.seq, msgs, ap.address)]

    def _end(self, vid: str, v: _Vehicle, result: str, code: int | None, detail: str | None, now: float,
             clock: Clock) -> list[Action]:
        assert v.pending is not None
        cmd = v.pending.cmd
        v.pending = None
        return [self._ack(vid, cmd, result, code, detail, clock), *self._release(vid, v, now, clock)]

    def _release(self, vid: str, v: _Vehicle, now: float, clock: Clock) -> list[Action]:
        if v.waiting is None:
            return []
        cmd, v.waiting = v.waiting, None
        return self._try(v, cmd, now, clock)

    def _refuse(self, v: _Vehicle, cmd: GuidanceCommand, reason: str, detail: str, clock: Clock) -> Publish:
        v.counts["commands_refused"] += 1
        v.counts[f"commands_refused_{reason}"] += 1
        return self._ack(cmd.vehicle, cmd, "not-sent", None, f"{reason}: {detail}", clock)

    def _ack(self, vid: str, cmd: GuidanceCommand, result: str, code: int | None, detail: str | None,
             clock: Clock) -> Publish:
        known = clock(vid)
        t_ns = known[0] if known is not None else cmd.t_ns
        text = detail[:256] if detail else None  # schemas.messages.Text
        return Publish(GuidanceAck(t_ns, vid, cmd.seq, result, self.command_name, code, text))

    def _from_autopilot(self, sysid: int, compid: int) -> tuple[str, _Vehicle] | None:
        for vid, v in self._vehicles.items():
            ap = v.autopilot
            if ap is not None and ap.sysid == sysid and ap.compid == compid:
                return vid, v
        return None

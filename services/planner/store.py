"""The planning service's inputs: the newest of each, written by Zenoh callbacks, and the snapshot a planning step
plans on, taken when the source clock crosses the step (one a second of source time)."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np

from rssiloc.schemas.messages import (
    AutopilotState,
    Calibration,
    Estimate,
    GuidanceAck,
    GuidancePlan,
    RssiSample,
    VehiclePosition,
)
from rssiloc.services.planner import safety
from rssiloc.services.planner.machine import Inputs
from rssiloc.services.planner.search_state import ChannelView, SampleTrack
from rssiloc.services.runtime.bus.source_clock import SourceClock

NS = 1_000_000_000
STEP_NS = NS  # one planning step per second of source time
MAX_SAMPLES = 36_000  # per channel: ten hours of 1 Hz scans; older ones are dropped first
MAX_CHANNELS = 256  # every channel id there is
ML = "ml"  # the one method with a covariance and a 95% radius
HISTORY_SETTLE_S = 3.0  # after start, before the first step: the late-joiner history arrives (ms on a LAN)


class _Samples:
    """One channel's samples, append-only numpy buffers (a snapshot is views of the first n rows: later appends
    write past n, so a snapshot never changes)."""

    def __init__(self) -> None:
        self.n = 0
        self.t = np.zeros(64, dtype=np.int64)
        self.f = np.zeros((5, 64))  # lat, lon, alt_m, rel_alt_m, rssi_dbm

    def add(self, s: RssiSample) -> None:
        if self.n == MAX_SAMPLES:  # drop the oldest half at once: amortised O(1), snapshots keep their copies
            keep = MAX_SAMPLES // 2
            self.t = self.t[self.n - keep:self.n].copy()
            self.f = self.f[:, self.n - keep:self.n].copy()
            self.n = keep
        if self.n == self.t.shape[0]:
            self.t = np.concatenate([self.t, np.zeros_like(self.t)])
            self.f = np.concatenate([self.f, np.zeros_like(self.f)], axis=1)
        self.t[self.n] = s.t_ns
        self.f[:, self.n] = (s.lat, s.lon, s.alt_m, s.rel_alt_m, s.rssi_dbm)
        self.n += 1

    def view(self) -> SampleTrack:
        n, f = self.n, self.f
        track = SampleTrack(self.t[:n], f[0, :n], f[1, :n], f[2, :n], f[3, :n], f[4, :n])
        for a in (track.t_ns, track.lat, track.lon, track.alt_m, track.rel_alt_m, track.rssi_dbm):
            a.flags.writeable = False
        return track


@dataclass
class _Latest:
    position: VehiclePosition | None = None
    autopilot: AutopilotState | None = None
    now_ns: int = 0
    first_sample_ns: int | None = None


class Store:
    """The newest inputs, written by Zenoh callbacks, read by the planning thread (one lock, held briefly)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.latest = _Latest()
        self.estimates: dict[int, Estimate] = {}
        self.calibrations: dict[int, Calibration] = {}
        self.samples: dict[int, _Samples] = {}
        self.acks: list[GuidanceAck] = []
        self.resume: GuidancePlan | None = None
        self.published_plan = False
        self.wake = threading.Event()
        self.next_step_ns: int | None = None
        self.last_input_wall = time.monotonic()
        self.ignored_methods = 0
        self.skipped = 0
        self.pending: Inputs | None = None
        self.settled = False  # no step before the history has had HISTORY_SETTLE_S to arrive
        self.clock = SourceClock()  # a lone wild timestamp (a year ahead) neither moves "now" nor becomes an input

    def settle(self) -> None:
        """The history has had its time: the first step plans on everything now, then one per second."""
        with self.lock:
            self.settled = True
            if self.latest.now_ns:
                self.next_step_ns = (self.latest.now_ns // STEP_NS + 1) * STEP_NS
                self.pending = self._inputs()
                self.wake.set()

    def _clock(self, t_ns: int) -> None:
        """Advance the source clock (under the lock; the time already admitted); wake the planner once it passes
        the next step."""
        self.last_input_wall = time.monotonic()
        self.latest.now_ns = self.clock.now_ns
        if self.settled and (self.next_step_ns is None or self.latest.now_ns >= self.next_step_ns):
            self.next_step_ns = (self.latest.now_ns // STEP_NS + 1) * STEP_NS
            if self.pending is not None:
                self.skipped += 1  # the planner is still on an older step: this one replaces the one it missed
            # the step's inputs are what had arrived when the source clock crossed the step, whenever the planning
            # thread gets to it: a replay, or a busier computer, plans on the same data
            self.pending = self._inputs()
            self.wake.set()

    def on_position(self, _key: str, m: VehiclePosition) -> None:
        with self.lock:
            if not self.clock.admit(m.t_ns):
                return
            if self.latest.position is None or m.t_ns >= self.latest.position.t_ns:
                self.latest.position = m
            self._clock(m.t_ns)

    def on_autopilot(self, _key: str, m: AutopilotState) -> None:
        with self.lock:
            if not self.clock.admit(m.t_ns):
                return
            if self.latest.autopilot is None or m.t_ns >= self.latest.autopilot.t_ns:
                self.latest.autopilot = m
            self._clock(m.t_ns)

    def on_sample(self, _key: str, m: RssiSample) -> None:
        with self.lock:
            if not self.clock.admit(m.t_ns):
                return
            buf = self.samples.get(m.channel)
            if buf is None:
                if len(self.samples) >= MAX_CHANNELS:
                    return
                buf = self.samples[m.channel] = _Samples()
            buf.add(m)
            if self.latest.first_sample_ns is None or m.t_ns < self.latest.first_sample_ns:
                self.latest.first_sample_ns = m.t_ns
            self._clock(m.t_ns)

    def on_estimate(self, _key: str, m: Estimate) -> None:
        with self.lock:
            if m.method != ML:
                self.ignored_methods += 1
                return
            if m.t_ns > self.clock.now_ns + round(self.clock.jump_s * NS):  # an estimate never moves the clock
                self.clock.refused += 1
                return
            old = self.estimates.get(m.channel)
            if old is None or m.t_ns >= old.t_ns:
                self.estimates[m.channel] = m
            self.last_input_wall = time.monotonic()

    def on_calibration(self, _key: str, m: Calibration) -> None:
        with self.lock:
            old = self.calibrations.get(m.channel)
            if old is None or m.t_ns >= old.t_ns:
                self.calibrations[m.channel] = m

    def on_ack(self, _key: str, m: GuidanceAck) -> None:
        with self.lock:
            self.acks.append(m)

    def on_plan(self, _key: str, m: GuidancePlan) -> None:
        with self.lock:
            # a plan heard before this planner published its first is a previous planner's: resume from it (later
            # ones are this planner's own, delivered back to its session)
            if not self.published_plan and (self.resume is None or m.t_ns >= self.resume.t_ns):
                self.resume = m

    def _inputs(self) -> Inputs:
        """Everything now (under the lock): O(channels), the samples as views."""
        chans = sorted(set(self.samples) | set(self.estimates))
        views = {ch: ChannelView(ch, self.estimates.get(ch), self.calibrations.get(ch),
                                 self.samples[ch].view() if ch in self.samples else SampleTrack.empty())
                 for ch in chans}
        return Inputs(self.latest.now_ns, self.latest.position, self.latest.autopilot, views,
                      self.latest.first_sample_ns)

    def take(self) -> tuple[Inputs | None, list[GuidanceAck], GuidancePlan | None]:
        """The pending step's inputs (None when there is none), the acks since the last take, a plan to resume."""
        with self.lock:
            inputs, self.pending = self.pending, None
            acks, self.acks = self.acks, []
            resume, self.resume = self.resume, None
            return inputs, acks, resume

    def guided_now(self) -> bool:
        """The newest autopilot state, at the newest source time, still says GUIDED."""
        with self.lock:
            return safety.guided_reason(self.latest.now_ns, self.latest.autopilot) is None

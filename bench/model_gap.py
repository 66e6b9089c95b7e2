"""Our simulator's model of the autopilot against the real one, without the planner's chaos in between: a SITL
flight's accepted go-tos replayed into services/simulator's aircraft at the same times after lift-off (in calm air,
as SITL flies), and the two tracks compared scan by scan (bench_sitl prints it for every planner flight).

The closed-loop figures of the two differ by more than the model (the same seed flown twice on SITL ended at 47 m and
127 m: a few seconds of timing moves the planner onto another path); fed the same commands, the tracks differ only by
how each aircraft flies them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from rssiloc.services.simulator import modes as M
from rssiloc.services.simulator.guidance import MODE_GUIDED
from rssiloc.services.simulator.live import LiveFlight
from rssiloc.services.simulator.scenarios import build
from tests.support.sitl_flight import NS, SETUP, SitlFlight


@dataclass(frozen=True)
class ModelGap:
    """Over the commanded part of the flight (from the first accepted go-to to the mark): the ground each flew (m,
    scan to scan) and the distance between the two positions at each scan (median and 90th percentile, m);
    replayed: go-tos given to the model, rejected: those it refused."""

    sitl_path_m: float
    model_path_m: float
    gap_median_m: float
    gap_p90_m: float
    replayed: int
    rejected: int


def model_gap(f: SitlFlight, upto_s: float) -> ModelGap | None:
    """The gap over f's first upto_s after take-off; None for a flight without accepted go-tos or scans."""
    accepted = {a.seq: a.t_ns for a in f.acks if a.result == "accepted"}
    cmds = sorted(((accepted[c.seq] - f.liftoff_ns) / NS, c) for c in f.commands if c.seq in accepted)
    if not cmds or len(f.track) < 2:
        return None
    sc = build(f.scenario, f.seed, f.world)
    sc = dataclasses.replace(sc, wind=dataclasses.replace(sc.wind, speed=0.0, gust_std=0.0))
    end_s = (f.airborne_ns - f.liftoff_ns) / NS + upto_s
    _vehicle, airframe, alt_m = SETUP[f.scenario]
    # SITL's pilot takes off in GUIDED (a plane: TAKEOFF), so the aircraft holds once up: the replay switches to
    # GUIDED when the SITL flight was 1 m below its altitude (our take-off leg ends there), or at the first go-to
    up_s = next(((t - f.liftoff_ns) / NS for t, _la, _lo, h in f.track if h >= alt_m - 1.0), cmds[0][0])
    guided_s = min(cmds[0][0], up_s)
    fl = LiveFlight(sc, f.seed, airframe=airframe, duration_s=end_s + 60.0)
    t0, lift, k, rejected, ours = fl.t_ns, None, 0, 0, []
    while not fl.done and (lift is None or (fl.t_ns - t0) / NS - lift <= end_s):
        t = (fl.step().t_ns - t0) / NS
        x, y, h = fl.position_xy()
        if lift is None and h >= 1.0:  # the SITL flight's clock starts at its first scan 1 m up
            lift = t
        if lift is None:
            continue
        if fl.mode != MODE_GUIDED and t - lift >= guided_s:
            fl.set_mode(M.reported(MODE_GUIDED, airframe))
        while k < len(cmds) and cmds[k][0] <= t - lift:
            rejected += not fl.command(cmds[k][1])[0]
            k += 1
        ours.append((t - lift, x, y))
    if len(ours) < 2:
        return None
    mine = np.array(ours)
    tr = np.array([(p[0], p[1], p[2]) for p in f.track], dtype=float)
    ts = (tr[:, 0] - f.liftoff_ns) / NS
    keep = (ts >= cmds[0][0]) & (ts <= min(end_s, float(mine[-1, 0])))
    if np.count_nonzero(keep) < 2:
        return None
    sx, sy = fl.frame.to_local(tr[keep, 1], tr[keep, 2])
    ox, oy = np.interp(ts[keep], mine[:, 0], mine[:, 1]), np.interp(ts[keep], mine[:, 0], mine[:, 2])
    gap = np.hypot(ox - sx, oy - sy)
    def flown(x: np.ndarray, y: np.ndarray) -> float:
        return float(np.sum(np.hypot(np.diff(x), np.diff(y))))

    return ModelGap(flown(sx, sy), flown(ox, oy), float(np.median(gap)), float(np.percentile(gap, 90)), k, rejected)

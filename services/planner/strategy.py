"""The planner's method: fly where the next readings tell most about the unfound transmitters' positions.

`choose(state, now_ns) -> Decision`, pure and stateless (source time only; the readings in the state, and a
fixed-wing's commanded point, are the memory, so a replay decides alike). The method is docs/ARCHITECTURE.md's "The
planner's information strategy".
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from rssiloc.schemas.messages import Estimate, Waypoint
from rssiloc.services.planner import candidates as cand
from rssiloc.services.planner import safety
from rssiloc.services.planner.found import is_found
from rssiloc.services.planner.posterior import grid_posterior, modes
from rssiloc.services.planner.search_state import ChannelView, Decision, SearchState
from rssiloc.services.runtime.geo.frame import LocalFrame
from rssiloc.services.runtime.information import (
    Solution,
    circle_radius,
    prior_information,
    reading_jacobian,
    whiten,
)
from rssiloc.services.runtime.model_constants import COVERAGE_INFLATION, D0_M

Array = npt.NDArray[np.float64]
DEFAULT_SIGMA_DB = 4.0  # shadowing std when the estimate carries none
P0_SD_DB = 2.0  # what the samples so far leave unknown of P0 and n (an Estimate carries no P0/n covariance)
N_SD = 0.2
TILT_SD = 0.5  # the elevation pattern's coefficient, marginalised: readings near overhead (antenna nulls, the tilt
# ml fits) locate less than the bare path-loss model says, so a plan does not hang above the estimate
REVISIT_CORR_MIN_M = 100.0  # revisit_weights' correlation distance at least: the region fits L up to 120 m, but
# shadowing also varies over 150 m and more (two-scale worlds), and a plan that spreads its readings wider averages it
# out (bench_search, 4 worlds x 16 seeds: paired 10-min ratio geo-mean 0.72 against 0.77 at the fitted L)
CORR_M = 30.0  # shadowing correlation distance along a path, m, where the Estimate carries none (shadowing_corr_m)
TX_HEIGHT_M = 1.5  # transmitters' antenna height above home assumed, m
READING_INTERVAL_S = 1.0  # the sensor reports once a second
HORIZON_S = {"multirotor": 30.0, "fixed-wing": 60.0}  # readings predicted per candidate (a fixed-wing turns slowly)
# multirotor: faster spreads 1 Hz readings over more independent shadowing, up to what the autopilot flies
# (AirframeLimits.guided_max_mps), so the readings are predicted where they fall
SEARCH_SPEED_MPS = 12.0
FOUND_MARGIN = 0.7  # information beyond a 95% radius of 0.7 x the found radius counts nothing
OVERHEAD_S = 4.0  # per command: a multirotor's acceleration and stop, a fixed-wing's turn-in
EDGE_MARGIN_M = 15.0  # a multirotor's targets at least this far inside the fence: its overshoot and GPS error
KEEP_BONUS = 0.15  # score bonus (fraction) of a candidate straight along the current velocity
# a fixed-wing keeps the point it was commanded to unless another scores this much (fraction) more: without it, it
# turned back and forth between far-apart points every 2 s near the fence (gtu-sim outside seed 7: 470 m south,
# then 1,700 m north), flying neither
COMMIT_MARGIN = 0.25
EXPLORE_FRACTION = 0.6  # the exploration loop's size, as a fraction of the fence's box about its centre
EXPLORE_LOOKAHEAD_M = 80.0  # the exploration carrot's distance ahead along the loop
TEMPER = 4.0  # the grid posterior's readings count once per this many correlation distances of track
OTHERS_WEIGHT = 0.5  # the share of the plan's information bought about the grid posterior's other places
MIN_SEARCH_SAMPLES = 60  # the exploration loop goes on until an estimate has this many samples: ml's first fits
# on a short arc are erratic (95% radii of 20 m 200 m off in the simulator), and a plan about a wrong point confirms it
MAX_SCALE_M = 400.0  # the candidate rings' scale is the 95% radius clamped to [MIN_SCALE_M, MAX_SCALE_M]
MIN_SCALE_M = 40.0
PLAN_ON_PLACES = True  # plan on the estimate's region places where it carries them (places_linearisation)
MAX_PLACE_RADIUS_M = 100_000.0  # a place's radius is clipped to this (an Estimate may carry any non-negative one)
REFINE_FRACTION = 0.5  # --after-found refine: the found channels' regions are shrunk on toward this x found radius


def choose(state: SearchState, now_ns: int) -> Decision:
    """The next decision at source time now_ns (see the module docstring). Deterministic."""
    alt = float(min(max(state.alt_m, state.alt_min_m), state.alt_max_m))
    if state.time_left_s <= 0.0:
        return Decision([], None, reason="time budget used")
    fence = state.fence
    live = {c: ch for c, ch in sorted(state.channels.items())
            if c not in state.found and _usable(ch.estimate)
            and ch.estimate is not None and ch.estimate.n_samples >= MIN_SEARCH_SAMPLES}
    ring = fence.rings_xy[0]
    box = np.array([ring[:, 0].min(), ring[:, 1].min(), ring[:, 0].max(), ring[:, 1].max()])
    here = fence.to_local(state.position.lat, state.position.lon)[0]
    if not live and state.refine:
        refine = {c: ch for c, ch in sorted(state.channels.items()) if _usable(ch.estimate)}
        if refine:
            tighter = dataclasses.replace(state, found_radius_m=REFINE_FRACTION * state.found_radius_m)
            d = _search(tighter, here, box, refine, alt)
            return dataclasses.replace(d, reason=f"refining the found: {d.reason}"[:256])
    if not live:
        if state.channels and all(c in state.found for c in state.channels):
            return Decision([], None, reason="every channel heard is found")
        return _explore(state, here, box, alt)
    return _search(state, here, box, live, alt)


# -- exploration before any estimate --------------------------------------------------------------------------------
def explore_loop(box_xy: Array | None, here: tuple[float, float]) -> Array:
    """The exploration loop (V, 2) m, counter-clockwise: the box (lo_x, lo_y, hi_x, hi_y) shrunk to EXPLORE_FRACTION
    about its centre (no box: a 180 m square about `here`)."""
    if box_xy is None:
        cx, cy, hx, hy = here[0], here[1], 90.0, 90.0
    else:
        cx, cy = 0.5 * (box_xy[0] + box_xy[2]), 0.5 * (box_xy[1] + box_xy[3])
        hx, hy = EXPLORE_FRACTION * 0.5 * (box_xy[2] - box_xy[0]), EXPLORE_FRACTION * 0.5 * (box_xy[3] - box_xy[1])
    return np.array([[cx + hx, cy - hy], [cx + hx, cy + hy], [cx - hx, cy + hy], [cx - hx, cy - hy]])


def carrot(loop: Array, here: tuple[float, float], ahead_m: float) -> Array:
    """The point ahead_m along the closed polyline `loop` (V, 2) from the point of it nearest `here`, m."""
    a, b = loop, np.roll(loop, -1, axis=0)
    seg = b - a
    ln = np.maximum(np.hypot(seg[:, 0], seg[:, 1]), 1e-9)
    t = np.clip(np.sum((np.asarray(here) - a) * seg, axis=1) / ln**2, 0.0, 1.0)
    near = a + t[:, None] * seg
    i = int(np.argmin(np.hypot(near[:, 0] - here[0], near[:, 1] - here[1])))
    s = float(np.concatenate(([0.0], np.cumsum(ln)))[i] + t[i] * ln[i] + ahead_m) % float(ln.sum())
    j = int(np.searchsorted(np.cumsum(ln), s, side="right"))
    s0 = float(np.concatenate(([0.0], np.cumsum(ln)))[j])
    return np.asarray(a[j] + (s - s0) / ln[j] * seg[j], dtype=float)


def _explore(state: SearchState, here: Array, box: Array, alt: float) -> Decision:
    loop = explore_loop(box, (float(here[0]), float(here[1])))
    for ahead in (EXPLORE_LOOKAHEAD_M, 2 * EXPLORE_LOOKAHEAD_M, 4 * EXPLORE_LOOKAHEAD_M):
        p = carrot(loop, (float(here[0]), float(here[1])), ahead)
        if bool(_legs_ok(state, here, p[None, :])[0]):
            return Decision([_waypoint(state, p, alt)], None, reason="no estimate yet: exploration loop",
                            speed_mps=_speed(state), extra={"explore": 1.0})
    return Decision([], None, reason="no exploration leg inside the fence", extra={"explore": 1.0})


# -- the information search -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Lin:
    """A channel's linearisation: the solutions to average over (estimate, sigma points, mirror), the prior
    information (4, 4), the cap on its gain (nats) and its current 95% radius (m)."""

    sols: tuple[Solution, ...]
    prior: Array
    cap: float
    r95: float
    hypotheses: tuple[tuple[float, float], ...] = ()  # the estimate, its mirror, the grid posterior's other modes
    weights: tuple[float, ...] = ()  # of each of sols, summing to 1
    priors: tuple[Array, ...] = ()  # per solution its own prior information (empty: `prior` for each)
    caps: tuple[float, ...] = ()  # per solution the cap on its gain (empty: `cap` on the weighted sum)
    scales: tuple[float, ...] = ()  # per hypothesis the candidate rings' scale, m (empty: r95)


def linearisation(ch: ChannelView, frame: LocalFrame, found_radius_m: float, box: Array | None = None,
                  dz_m: float | None = None) -> _Lin:
    """The channel's current solution, and where else to linearise, in the frame: the estimate (weight 1/2) and,
    when its 95% radius is over twice found_radius_m, its +-1 sd sigma points (1/8 each); the mirror when ambiguous;
    and the modes of the grid posterior of the channel's samples (posterior.py; over `box`, readings dz_m above the
    transmitter) farther from the estimate than its 95% radius, weighted by their mass. Weights sum to 1."""
    est = ch.estimate
    assert est is not None and est.cov_ee_m2 is not None and est.cov_en_m2 is not None and est.cov_nn_m2 is not None
    if PLAN_ON_PLACES and est.region_places:
        return places_linearisation(ch, frame, found_radius_m)
    x, y = frame.to_local([est.lat], [est.lon])
    cov = _psd(np.array([[est.cov_ee_m2, est.cov_en_m2], [est.cov_en_m2, est.cov_nn_m2]], dtype=float))
    base = _base_solution(ch, float(x[0]), float(y[0]))
    pts: list[tuple[float, float]] = [(base.x_m, base.y_m)]
    wts = [1.0]
    hyp = [pts[0]]
    lam, vec = np.linalg.eigh(cov)
    r95 = float(est.radius95_m if est.radius95_m is not None else 2.45 * math.sqrt(float(lam[-1])))
    if r95 > 2.0 * found_radius_m:  # far from found: the linearisation point itself is uncertain
        wts = [0.5]
        for i in range(2):
            s = math.sqrt(float(lam[i])) * vec[:, i]
            pts += [(base.x_m + s[0], base.y_m + s[1]), (base.x_m - s[0], base.y_m - s[1])]
            wts += [0.125, 0.125]
    if est.ambiguous and est.mirror_lat is not None and est.mirror_lon is not None:
        mx, my = frame.to_local([est.mirror_lat], [est.mirror_lon])
        pts.append((float(mx[0]), float(my[0])))
        wts = [w * 0.75 for w in wts] + [0.25]
        hyp.append(pts[-1])
    tr = ch.samples
    if box is not None and dz_m is not None and len(tr) >= MIN_SEARCH_SAMPLES:
        sx, sy = frame.to_local(tr.lat, tr.lon)
        # tempered (readings TEMPER correlation distances apart count as one): the model ml and the grid share is
        # wrong near NLOS patches and antenna nulls, so the second opinion is kept wide
        gpts, mass = grid_posterior(sx, sy, tr.rel_alt_m - TX_HEIGHT_M, tr.rssi_dbm, box, TEMPER * CORR_M,
                                    base.d0_m)
        others = [(mx_, my_, m) for mx_, my_, m in modes(gpts, mass, min_mass=0.03, most=8)
                  if math.dist((mx_, my_), pts[0]) > max(r95, found_radius_m)]
        # a confidently wrong fit would be confirmed by plans about it alone: the other places share OTHERS_WEIGHT
        total_m = sum(m for _x, _y, m in others)
        if total_m > 0:
            wts = [w * (1.0 - OTHERS_WEIGHT) for w in wts]
            for mx_, my_, m in others:
                pts.append((mx_, my_))
                wts.append(OTHERS_WEIGHT * m / total_m)
                hyp.append((mx_, my_))
    total_w = sum(wts)
    sols = tuple(Solution(px, py, base.p0_dbm, base.n, base.sigma_db, base.d0_m, base.corr_m) for px, py in pts)
    return _Lin(sols, _prior(ch, cov), _gain_cap(r95, found_radius_m), r95, tuple(hyp),
                tuple(w / total_w for w in wts))


def _base_solution(ch: ChannelView, x: float, y: float) -> Solution:
    """The channel's path loss and shadowing (the estimate's, else its calibration's, else defaults) at x, y m."""
    est, cal = ch.estimate, ch.calibration
    assert est is not None
    sigma = est.iteration_error if est.method == "ml" and est.iteration_error else (
        cal.sigma_db if cal is not None and cal.sigma_db > 0 else DEFAULT_SIGMA_DB)
    return Solution(x, y, float(est.p0_dbm if est.p0_dbm is not None else -40.0),
                    float(est.n if est.n is not None else 2.0), float(max(sigma, 0.5)),
                    float(est.d0_m or D0_M), float(est.shadowing_corr_m or CORR_M))


def _prior(ch: ChannelView, cov_xy: Array) -> Array:
    """The prior information (5, 5) of a position covariance cov_xy (2, 2) m^2 with what the channel's calibration
    leaves unknown of P0 and n (at least P0_SD_DB, N_SD) and the pattern's TILT_SD."""
    cal = ch.calibration
    p0_sd = max(cal.p0_se_db or 0.0, P0_SD_DB) if cal is not None else P0_SD_DB
    n_sd = max(cal.n_se or 0.0, N_SD) if cal is not None else N_SD
    return prior_information(cov_xy, p0_sd, n_sd, TILT_SD)


def _gain_cap(r95_m: float, found_radius_m: float) -> float:
    """Nats worth buying about a place of 95% radius r95_m: shrinking it below FOUND_MARGIN x found counts nothing."""
    return max(4.0 * math.log(max(r95_m, 1e-6) / (FOUND_MARGIN * found_radius_m)), 0.05)


def places_linearisation(ch: ChannelView, frame: LocalFrame, found_radius_m: float) -> _Lin:
    """The linearisation on the estimate's region places (Estimate.region_places: the parts of its posterior's 95%
    set): each place a hypothesis weighted by its probability, with a prior as wide as the place itself (its 95%
    radius over 2.45, the 95% radius of a 2-D Gaussian's sd) and its own cap; the place holding the estimate is
    linearised at the estimate and, when wide, its +-1 sd sigma points (as `linearisation`)."""
    est = ch.estimate
    assert est is not None and est.region_places
    places = est.region_places
    px, py = frame.to_local([p.lat for p in places], [p.lon for p in places])
    ex, ey = frame.to_local([est.lat], [est.lon])
    base = _base_solution(ch, float(ex[0]), float(ey[0]))
    home = int(np.argmin(np.hypot(px - base.x_m, py - base.y_m)
                         / np.clip([p.radius_m for p in places], 1.0, MAX_PLACE_RADIUS_M)))
    masses = [p.mass for p in places] if sum(p.mass for p in places) > 0 else [1.0] * len(places)
    total = sum(masses)
    pts: list[tuple[float, float]] = []
    wts: list[float] = []
    priors: list[Array] = []
    caps: list[float] = []
    hyp: list[tuple[float, float]] = []
    scales: list[float] = []
    order = [home] + [i for i in range(len(places)) if i != home]
    for i in order:
        r = float(np.clip(places[i].radius_m, 1.0, MAX_PLACE_RADIUS_M))
        sd = r / 2.45
        prior = _prior(ch, np.diag([sd * sd, sd * sd]))
        cx, cy = (base.x_m, base.y_m) if i == home else (float(px[i]), float(py[i]))
        here = [(cx, cy)]
        split = [1.0]
        if r > 2.0 * found_radius_m:  # far from found: the linearisation point itself is uncertain
            here += [(cx + sd, cy), (cx - sd, cy), (cx, cy + sd), (cx, cy - sd)]
            split = [0.5, 0.125, 0.125, 0.125, 0.125]
        m = masses[i] / total
        pts += here
        wts += [m * f for f in split]
        priors += [prior] * len(here)
        caps += [_gain_cap(r, found_radius_m)] * len(here)
        hyp.append((cx, cy))
        scales.append(r)
    sols = tuple(Solution(qx, qy, base.p0_dbm, base.n, base.sigma_db, base.d0_m, base.corr_m) for qx, qy in pts)
    r95 = float(est.radius95_m if est.radius95_m is not None else places[home].radius_m)
    return _Lin(sols, priors[0], _gain_cap(r95, found_radius_m), r95, tuple(hyp), tuple(wts), tuple(priors),
                tuple(caps), tuple(scales))


def revisit_weights(paths_xy: Array, past_xy: Array | None, corr_m: float = CORR_M) -> Array:
    """Per predicted reading (C, K) the share of its information that is new: 1 - rho^2, rho = exp(-d / corr_m), d
    the horizontal distance (m) to the nearest reading already taken (past_xy (N, 2) m; None or empty: all new).
    A reading where the aircraft has been shares that place's shadowing with the old one (the AR(1) innovation is
    1 - rho^2 of its variance): so a planner that creeps about one spot, or comes back to it, expects nothing from
    it, as an honest estimator gains nothing (the hover trap, across calls as well as within one path)."""
    if past_xy is None or len(past_xy) == 0:
        return np.ones(paths_xy.shape[:2])
    d, _ = cKDTree(past_xy).query(paths_xy.reshape(-1, 2))
    rho = np.exp(-np.asarray(d, dtype=float) / corr_m).reshape(paths_xy.shape[:2])
    return np.asarray(-np.expm1(2.0 * np.log(np.maximum(rho, 1e-300))), dtype=float)


def expected_gain(c3: Array, sol: Solution, prior: Array, weights: Array, radius: bool = True
                  ) -> tuple[Array, Array]:
    """runtime.information.expected_information with a weight (C, K) on each reading's information (its new share,
    revisit_weights): (log det gain (C,) nats, expected 95% radius (C,) m; NaN unless `radius`). Readings on the
    estimator's scale (COVERAGE_INFLATION), P0 and n marginalised."""
    w = whiten(reading_jacobian(c3, sol, pattern=prior.shape[0] == 5), c3, sol.corr_m) * np.sqrt(weights)[..., None]
    f_new = np.matmul(w.transpose(0, 2, 1), w) / (sol.sigma_db**2 * COVERAGE_INFLATION)
    cov = np.linalg.inv(f_new + prior)[:, :2, :2]
    cov = 0.5 * (cov + cov.transpose(0, 2, 1))
    prior_cov = np.linalg.inv(prior)[:2, :2]
    det = cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] ** 2
    gain = math.log(float(prior_cov[0, 0] * prior_cov[1, 1] - prior_cov[0, 1] ** 2)) - np.log(det)
    return np.asarray(gain, dtype=float), circle_radius(cov) if radius else np.full(len(cov), np.nan)


def score_paths(paths_xy: Array, dz_m: float, lins: dict[int, _Lin], past_xy: Array | None = None
                ) -> tuple[Array, dict[int, tuple[Array, Array]]]:
    """Each path's (C, K, 2) m summed capped gain (C,) nats over the channels, and per channel its capped gain and
    expected 95% radius (both (C,)) at its estimate; past_xy (N, 2) m the readings already taken (revisit_weights)."""
    c3 = np.concatenate((paths_xy, np.full((*paths_xy.shape[:2], 1), dz_m)), axis=-1)
    # the longest correlation any channel's region found: readings closer than it add little to any of them
    corr = max((lin.sols[0].corr_m for lin in lins.values() if lin.sols), default=CORR_M)
    corr = max(corr, REVISIT_CORR_MIN_M)
    weights = revisit_weights(paths_xy, past_xy, corr)
    total = np.zeros(paths_xy.shape[0])
    per: dict[int, tuple[Array, Array]] = {}
    for c, lin in lins.items():
        gains = np.zeros(paths_xy.shape[0])
        radius = np.zeros(paths_xy.shape[0])
        wts = lin.weights or (1.0 / len(lin.sols),) * len(lin.sols)
        for j, (sol, wj) in enumerate(zip(lin.sols, wts, strict=True)):
            g, r = expected_gain(c3, sol, lin.priors[j] if lin.priors else lin.prior, weights, radius=j == 0)
            gains += wj * (np.minimum(g, lin.caps[j]) if lin.caps else g)
            if j == 0:
                radius = r
        g = np.minimum(gains, lin.cap)
        per[c] = (g, radius)
        total += g
    return total, per


def _search(state: SearchState, here: Array, box: Array, live: dict[int, ChannelView], alt: float) -> Decision:
    af, frame = state.airframe, state.fence.frame
    lins = {c: linearisation(ch, frame, state.found_radius_m, box, alt - TX_HEIGHT_M) for c, ch in live.items()}
    centres = [(hx, hy, float(min(max(r, MIN_SCALE_M), MAX_SCALE_M)))
               for lin in lins.values()
               for (hx, hy), r in zip(lin.hypotheses, lin.scales or (lin.r95,) * len(lin.hypotheses), strict=True)]
    h = (float(here[0]), float(here[1]))
    targets = cand.target_points(centres, box.reshape(2, 2), h)
    multirotor = af.hovers
    keep: int | None = None  # the commanded point's index among the passed candidates
    horizon = min(HORIZON_S["multirotor" if multirotor else "fixed-wing"], max(state.time_left_s, READING_INTERVAL_S))
    k = max(int(horizon / READING_INTERVAL_S), 1)
    pos = state.position
    speed = _speed(state)
    vel = np.array([pos.ve_mps, pos.vn_mps])
    if multirotor:
        targets = targets[_legs_ok(state, here, targets)]
        if not len(targets):
            return Decision([], None, reason="no candidate leg inside the fence")
        paths, fly_s = cand.multirotor_paths(h, targets, speed, k, READING_INTERVAL_S)
        denom = fly_s + OVERHEAD_S
    else:
        targets, paths, keep = _fixed_wing_candidates(state, here, targets, k)
        if not len(targets):
            return Decision([], None, reason="no candidate track inside the fence")
        denom = np.full(len(targets), k * READING_INTERVAL_S)
    total, per = score_paths(paths, alt - TX_HEIGHT_M, lins, past_positions(state))
    score = total / denom
    vn = float(np.hypot(*vel))
    if vn > 1.0:  # commitment without memory: keep going where the aircraft is already going
        rel = targets - here[None, :]
        d = rel / np.maximum(np.hypot(rel[:, 0], rel[:, 1]), 1e-9)[:, None]
        score = score * (1.0 + KEEP_BONUS * np.clip(d @ (vel / vn), 0.0, 1.0))
    best = int(np.argmax(score))
    kept = 0.0
    if keep is not None and score[best] <= (1.0 + COMMIT_MARGIN) * score[keep]:
        best, kept = keep, 1.0
    chan = max(per, key=lambda c: (float(per[c][0][best]), -c))
    r_pred = float(per[chan][1][best])
    reason = (f"most expected information per second: channel {chan} 95% radius {lins[chan].r95:.0f} -> "
              f"{r_pred:.0f} m in {k * READING_INTERVAL_S:.0f} s")
    return Decision([_waypoint(state, targets[best], alt)], chan, r_pred, float(total[best]), reason, speed,
                    {"score_per_s": float(score[best]), "candidates": float(len(targets)),
                     "horizon_s": float(k * READING_INTERVAL_S), "kept": kept})


def _fixed_wing_candidates(state: SearchState, here: Array, targets: Array, k: int
                           ) -> tuple[Array, Array, int | None]:
    """The targets (T, 2) m whose tracks pass the gate's checks, their predicted paths (T, k, 2) m and the index among
    them of the commanded point (SearchState.commanded, appended last; None when it has none or it fails)."""
    af, pos, h = state.airframe, state.position, (float(here[0]), float(here[1]))
    committed = _commanded_xy(state)
    if committed is not None:  # the last candidate: scored as the others, kept unless one is clearly better
        targets = np.concatenate((targets, committed[None, :]))
    wing = safety.fixed_wing_of(af, state.wind_en)  # at cruise: _speed's for a fixed-wing
    nose = safety.nose_rad(pos, state.wind_en)
    # checked over the whole horizon, scored on the k readings the budget has left: a short budget must not
    # shorten the check (gtu-sim outside seed 5 at 594 s: a kept point passed 7 s of track, the gate refused it)
    k_check = max(k, int(HORIZON_S["fixed-wing"] / READING_INTERVAL_S))
    paths = cand.fixed_wing_paths(h, nose, targets, wing, k_check, READING_INTERVAL_S)
    ok = _tracks_ok(state, here, nose, paths, targets, wing)
    passed = np.flatnonzero(ok)
    if state.wind_en != (0.0, 0.0) and passed.size:  # as the gate checks it: in still air too, where it passed
        calm = dataclasses.replace(wing, wind_en=(0.0, 0.0))
        still = cand.fixed_wing_paths(h, safety.heading_rad(pos), targets[passed], calm, k_check, READING_INTERVAL_S)
        ok[passed] = safety.turn_tracks_inside(state.fence, here, safety.heading_rad(pos), targets[passed], still,
                                               calm, READING_INTERVAL_S, safety.track_margin_m(af))
    keep = int(np.count_nonzero(ok)) - 1 if committed is not None and bool(ok[-1]) else None
    return targets[ok], paths[ok, :k], keep


# -- helpers --------------------------------------------------------------------------------------------------------
def _usable(est: Estimate | None) -> bool:
    return (est is not None and est.cov_ee_m2 is not None and est.cov_en_m2 is not None
            and est.cov_nn_m2 is not None
            and all(math.isfinite(v) for v in (est.cov_ee_m2, est.cov_en_m2, est.cov_nn_m2, est.lat, est.lon)))


def _commanded_xy(state: SearchState) -> Array | None:
    """The commanded point (SearchState.commanded) in the fence's frame (2,) m, None without one."""
    c = state.commanded
    if c is None:
        return None
    return np.asarray(state.fence.to_local(c.lat, c.lon), dtype=float).reshape(2)


def past_positions(state: SearchState) -> Array | None:
    """Where readings were taken so far, (N, 2) m in the fence's frame: the longest channel's track (the receiver
    scans every channel at each position), None without any."""
    tracks = [v.samples for v in state.channels.values() if len(v.samples)]
    if not tracks:
        return None
    tr = max(tracks, key=len)
    return state.fence.to_local(tr.lat, tr.lon)


def _psd(cov: Array) -> Array:
    """cov (2, 2) made symmetric positive definite (eigenvalues >= 1 m^2): an Estimate's rounding may not be."""
    lam, vec = np.linalg.eigh(0.5 * (cov + cov.T))
    return np.asarray(vec @ np.diag(np.maximum(lam, 1.0)) @ vec.T, dtype=float)


def _speed(state: SearchState) -> float:
    af = state.airframe
    if af.hovers:
        fastest = af.max_speed_mps if af.guided_max_mps is None else min(af.max_speed_mps, af.guided_max_mps)
        return float(min(max(SEARCH_SPEED_MPS, af.min_speed_mps), fastest))
    return float(af.cruise_mps)


def _waypoint(state: SearchState, xy: Array, alt: float) -> Waypoint:
    lat, lon = state.fence.frame.to_geodetic([float(xy[0])], [float(xy[1])])
    return Waypoint(float(lat[0]), float(lon[0]), alt, state.airframe.loiter_radius_m)


def _legs_ok(state: SearchState, here: Array, targets: Array) -> npt.NDArray[np.bool_]:
    """(T,) the straight leg from here to each target (T, 2) m (fence frame) may be flown."""
    starts = np.broadcast_to(here, targets.shape)
    # as the safety gate checks it: the leg itself inside the fence (the aircraft may be flying along its edge, inside
    # the margin), the target inside by the margin, and a multirotor's turn (out to its stopping point, then on)
    ok = (state.fence.segments_inside_xy(starts, targets, 0.0)
          & state.fence.points_inside_xy(targets, max(state.airframe.fence_margin_m, EDGE_MARGIN_M)))
    if state.airframe.brake_mps2 > 0.0:
        pos = state.position
        stop = safety.stopping_point_xy(here, (pos.ve_mps, pos.vn_mps), state.airframe)
        if not bool(state.fence.segments_inside_xy(here[None, :], stop[None, :], 0.0)[0]):
            return np.zeros(len(targets), dtype=bool)
        ok &= state.fence.segments_inside_xy(np.broadcast_to(stop, targets.shape), targets, 0.0)
    return np.asarray(ok)


def _tracks_ok(state: SearchState, here: Array, nose: float, paths: Array, targets: Array, wing: cand.FixedWing
              ) -> npt.NDArray[np.bool_]:
    """(C,) a fixed-wing's predicted track (C, K, 2) m from here on nose (rad), as `wing` flies (either way where
    the turn may go either way: safety.turn_tracks_inside), and its whole loiter circle about each target stay
    inside."""
    ok = safety.turn_tracks_inside(state.fence, here, nose, targets, paths, wing, READING_INTERVAL_S,
                                   safety.track_margin_m(state.airframe))
    r = max(state.airframe.loiter_radius_m, state.airframe.min_turn_radius_m)
    return np.asarray(ok & state.fence.circles_inside_xy(targets, r, state.airframe.fence_margin_m))


__all__ = ["carrot", "choose", "explore_loop", "is_found", "linearisation", "score_paths"]

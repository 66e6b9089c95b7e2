"""The estimator's logic, with no Zenoh: samples and calibrations in, estimates (and fitted calibrations) out.

Entry: `Estimator.on_sample(s)` / `on_calibration(cal)` -> `Outputs` to publish; unusable input raises `Rejected`.
Rationale and rules: docs/ARCHITECTURE.md, "Module notes".
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import TypeVar

import numpy as np

from rssiloc.schemas import keys
from rssiloc.schemas.messages import T_NS_MAX, Calibration, Estimate, RegionPlace, RssiSample
from rssiloc.services.estimator.calibration import D0_M, fit_pathloss
from rssiloc.services.estimator.hull import hull_vertices, max_pairwise_haversine_m
from rssiloc.services.estimator.loiter import LoiterParams, detect_first_loiter
from rssiloc.services.estimator.ml import FitOptions, MLSolution, Prior, Readings, ml_estimate, weak_prior
from rssiloc.services.estimator.ml.region import Region
from rssiloc.services.estimator.multilateration import LinearSolution
from rssiloc.services.estimator.paper import PaperParams, PaperTrack, paper_iteration, spread_ratio
from rssiloc.services.estimator.pathloss import PathLoss
from rssiloc.services.estimator.svd import svd_estimate
from rssiloc.services.estimator.track import Track
from rssiloc.services.runtime.geo.frame import LocalFrame, geodesic_distance_m, haversine_m

log = logging.getLogger(__name__)

DEFAULT_METHOD = "ml"  # the best measured (bench/bench_accuracy.py); the paper's method stays available by name
CAL_P0_SD_DB = 3.0  # a calibration's P0 as the ml prior: transmitter-to-transmitter spread of nominally equal units
CAL_N_SD = 0.3  # ... and its n: a loiter's n is fitted on another link (the beacon's)
RANK_BUS, RANK_FLAGS, RANK_LOITER = 0, 1, 2
N_PLAUSIBLE = (1.5, 6.0)  # outdoor path-loss exponents; a loiter fit outside is shadowing, not propagation
MAX_OFFSET_M = 500_000.0  # a solution this far from the first sample is a numerical runaway, not a transmitter
MIN_SHORT_TRACK = 10  # offline: a track shorter than one iteration gets an estimate from all its readings from here
# (vehicle, channel) tracks kept: a fleet of 16 aircraft x 16 channels, all live at once; ~10 kB each when new, and
# a 1 h flight at 1 Hz is ~0.3 MB, so a full table stays under ~100 MB where 3,000 made-up ids cost 243 MB unbounded
MAX_TRACKS = 256
MAX_TRACK_RADIUS_M = 100_000.0  # a UAV survey spans tens of km; the frame's scale error is 1e-4 at 100 km
RESTART_AFTER = 10  # far samples in a row that start a track afresh (fewer: one wild fix among good ones)

K = TypeVar("K")
V = TypeVar("V")


class Rejected(ValueError):
    """An input the engine cannot use: `reason` a counter suffix (rejected_<reason>), the message the detail."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason


@dataclass(frozen=True)
class Beacon:
    """A reference transmitter of known position: channel, lat/lon degrees, height above home m."""

    channel: int
    lat: float
    lon: float
    height_m: float = 0.0


@dataclass(frozen=True)
class FixedCalibration:
    p0_dbm: float
    d0_m: float
    n: float
    sigma_db: float = 0.0


@dataclass(frozen=True)
class EngineConfig:
    """site: where this runs; methods: names from METHODS; every: samples per iteration; channels: None = all;
    tx_height_m: transmitter height above home; n_prior: n when the loiter cannot fit it; paper: its parameters
    (its `every` is overridden by this one); fuse: a group id under which every vehicle's samples of a channel are
    estimated together (None: per vehicle); max_tracks: (vehicle, channel) tracks kept, least recently fed evicted;
    posterior_region: ml reports its posterior region under correlated shadowing (ml/region.py), else the fit's
    local covariance."""

    site: str = "gcs"
    methods: tuple[str, ...] = ("svd",)
    every: int = 50
    channels: frozenset[int] | None = None
    beacon: Beacon | None = None
    fixed: FixedCalibration | None = None
    n_prior: float = 2.0
    tx_height_m: float = 0.0
    paper: PaperParams = field(default_factory=PaperParams)
    loiter: LoiterParams = field(default_factory=LoiterParams)
    fuse: str | None = None
    max_tracks: int = MAX_TRACKS
    posterior_region: bool = True

    def __post_init__(self) -> None:
        bad = [m for m in self.methods if m not in METHODS]
        if bad or not self.methods:
            raise ValueError(f"unknown method(s) {bad}; choose from {', '.join(METHODS)}")
        if self.every < 1:
            raise ValueError("every must be >= 1")
        if self.max_tracks < 1:
            raise ValueError("max_tracks must be >= 1")
        keys.estimate(self.fuse or "v", 0, self.site)  # ValueError for a site or group id that is no key chunk


@dataclass
class Outputs:
    estimates: list[Estimate] = field(default_factory=list)
    calibrations: list[Calibration] = field(default_factory=list)

    def extend(self, other: Outputs) -> None:
        self.estimates.extend(other.estimates)
        self.calibrations.extend(other.calibrations)


class _Channel:
    def __init__(self, vehicle: str, channel: int, config: EngineConfig) -> None:
        self.vehicle = vehicle
        self.channel = channel
        self.track = Track()
        self.cals: dict[int, Calibration] = {}
        self.active: Calibration | None = None
        self.done = 0  # iterations computed with `active`
        self.dmax: list[float] = []  # dmax[i-1]: diameter of samples [0, i*every)
        self._hull: np.ndarray = np.zeros(0, dtype=np.intp)
        self._hull_n = 0
        self.papers = {m: PaperTrack(_paper_params(m, config)) for m in config.methods
                       if METHOD_TABLE[m].keeps_history}
        self.waiting_logged = False
        self.far: list[RssiSample] = []  # consecutive samples too far from the track (see RESTART_AFTER)

    def note_boundary(self, n: int) -> None:
        """Record the diameter of samples [0, n): the hull of the previous hull plus the new points (O(new))."""
        cand = np.concatenate((self._hull, np.arange(self._hull_n, n, dtype=np.intp)))
        tr = self.track
        v = cand[hull_vertices(tr.x[cand], tr.y[cand])]
        self._hull, self._hull_n = v, n
        self.dmax.append(max_pairwise_haversine_m(tr.lat[v], tr.lon[v], tr.x[v], tr.y[v]))


def _paper_params(method: str, config: EngineConfig) -> PaperParams:
    p = config.paper
    return dataclasses.replace(p, every=config.every, error_norm="rms" if method == "paper-rms" else p.error_norm)


class Estimator:
    """The pure estimator; see the module docstring. Not thread-safe: drive it from one thread."""

    def __init__(self, config: EngineConfig) -> None:
        self.config = config
        # least recently fed first (OrderedDict order): the eviction order of the bounded tables
        self.channels: OrderedDict[tuple[str, int], _Channel] = OrderedDict()
        self.beacons: OrderedDict[str, Track] = OrderedDict()
        self.loiter_cal: OrderedDict[str, Calibration] = OrderedDict()  # vehicle -> fitted (channel = beacon's)
        self.newest_t_ns = 0
        self.ignored = 0
        self.evicted = 0  # tracks, beacon tracks and loiter fits dropped by the max_tracks bound
        self.restarted = 0  # tracks started afresh on a run of far samples

    def _bounded(self, table: OrderedDict[K, V], key: K, value: V) -> V:
        """Insert `value` under `key` as the most recent, evicting the least recent beyond max_tracks."""
        table[key] = value
        table.move_to_end(key)
        while len(table) > self.config.max_tracks:
            old, _ = table.popitem(last=False)
            self.evicted += 1
            if self.evicted <= 5 or self.evicted % 1000 == 0:
                log.warning("state bound (%d): evicted %s (#%d)", self.config.max_tracks, old, self.evicted)
        return value

    # -- inputs -------------------------------------------------------------------------------------------------
    def on_sample(self, s: RssiSample) -> Outputs:
        """A sample's outputs; Rejected for a time or position no track can hold (the bus's schemas exclude them)."""
        check_sample(s)
        out = Outputs()
        self.newest_t_ns = max(self.newest_t_ns, s.t_ns)
        cfg = self.config
        if cfg.beacon is not None and s.channel == cfg.beacon.channel:
            out.extend(self._on_beacon(s))
            return out
        if cfg.channels is not None and s.channel not in cfg.channels:
            self.ignored += 1
            return out
        ch = self._channel(cfg.fuse or s.vehicle, s.channel, out)
        if _far(ch.track, s):
            ch.far.append(s)
            if len(ch.far) < RESTART_AFTER:
                raise Rejected("far_from_track", f"{s.vehicle} channel {s.channel}: ({s.lat}, {s.lon}) is over "
                                                 f"{MAX_TRACK_RADIUS_M / 1e3:.0f} km from its track")
            return self._restart(ch, out)
        ch.far.clear()
        ch.track.append(s.t_ns, s.lat, s.lon, s.rel_alt_m, s.rssi_dbm, attitude_rad(s))
        n = ch.track.n
        if n % cfg.every == 0:
            ch.note_boundary(n)
            if ch.active is None:
                if _runs_uncalibrated(cfg):
                    out.estimates.extend(self._iterate(ch, n // cfg.every, final=True))
                if not ch.waiting_logged:
                    log.info("%s channel %d: %d samples, waiting for a calibration", s.vehicle, s.channel, n)
                    ch.waiting_logged = True
            else:
                out.estimates.extend(self._iterate(ch, n // cfg.every, final=True))
                ch.done = n // cfg.every
        return out

    def _restart(self, ch: _Channel, out: Outputs) -> Outputs:
        """Start the track of `ch` afresh on its run of far samples (calibrations kept)."""
        log.warning("%s channel %d: %d samples in a row far from the track: starting it afresh there (%d dropped)",
                    ch.vehicle, ch.channel, len(ch.far), ch.track.n)
        fresh = _Channel(ch.vehicle, ch.channel, self.config)
        fresh.cals, fresh.active = ch.cals, ch.cals[min(ch.cals)] if ch.cals else None
        self.channels[(ch.vehicle, ch.channel)] = fresh
        self.restarted += 1
        for s in ch.far:
            with contextlib.suppress(Rejected):  # far from the fresh track too: counted once already
                out.extend(self.on_sample(s))
        return out

    def on_calibration(self, cal: Calibration) -> Outputs:
        """A Calibration from the bus: it outranks the flags and the loiter fit for its channel."""
        out = Outputs()
        if self.config.beacon is not None and cal.channel == self.config.beacon.channel:
            return out
        if self.config.channels is not None and cal.channel not in self.config.channels:
            return out
        ch = self._channel(self.config.fuse or cal.vehicle, cal.channel, out)
        out.extend(self._set_cal(ch, RANK_BUS, cal))
        return out

    # -- offline: a whole file at once ----------------------------------------------------------------------------
    def extend(self, vehicle: str, channel: int, t_ns: np.ndarray, lat: np.ndarray, lon: np.ndarray,
               rel_alt_m: np.ndarray, rssi_dbm: np.ndarray, attitude_rad: np.ndarray | None = None) -> int:
        """Offline: append a target channel's samples (arrays (N,), file order, each passing check_sample; attitude
        (N, 3) rad, NaN rows none) without computing; `finish()` then gives what the last on_sample iteration would
        have. The far_from_track rule applies as in on_sample (a far sample is left out; RESTART_AFTER in a row
        start the track afresh on them). Returns the samples on_sample would have rejected as far_from_track.
        Beacon samples still go through on_sample. Not to be mixed with on_sample on the same channel."""
        cfg = self.config
        if cfg.channels is not None and channel not in cfg.channels:
            self.ignored += int(np.size(t_ns))
            return 0
        if np.size(t_ns):
            self.newest_t_ns = max(self.newest_t_ns, int(np.max(t_ns)))
        ch = self._channel(cfg.fuse or vehicle, channel, Outputs())
        keep, restarts, rejected = _near_rows(ch.track, np.asarray(lat, dtype=float), np.asarray(lon, dtype=float))
        if restarts:  # a run of far samples restarted the track: what it held is dropped, as on_sample does
            fresh = _Channel(ch.vehicle, ch.channel, cfg)
            fresh.cals, fresh.active = ch.cals, ch.cals[min(ch.cals)] if ch.cals else None
            self.channels[(ch.vehicle, ch.channel)] = ch = fresh
            self.restarted += restarts
        att = None if attitude_rad is None else np.asarray(attitude_rad, dtype=float)[keep]
        ch.track.extend(np.asarray(t_ns)[keep], np.asarray(lat)[keep], np.asarray(lon)[keep],
                        np.asarray(rel_alt_m)[keep], np.asarray(rssi_dbm)[keep], att)
        return rejected

    def finish(self, all_iterations: bool = False) -> Outputs:
        """Offline: each channel's estimates at its last complete iteration with its final calibration: the same
        estimates on_sample would have ended with (a later calibration replays the iterations so far, so the last
        one always uses the final calibration). ml and svd are pure functions of the samples: computed once;
        paper keeps an iteration history, so its iterations are all computed. `all_iterations`: every iteration's
        estimates, in order, as on_sample gives them live when the final calibration is there from the start."""
        out = Outputs()
        every = self.config.every
        for ch in self.channels.values():
            last = ch.track.n // every
            if last == 0:
                out.estimates.extend(self._short_track(ch))
                continue
            if ch.papers or all_iterations:
                for i in range(len(ch.dmax) + 1, last + 1):
                    ch.note_boundary(i * every)
                for p in ch.papers.values():
                    p.iterations.clear()
                    p.best = None
            if ch.active is None:
                if _runs_uncalibrated(self.config):
                    for i in range(1 if all_iterations else last, last + 1):
                        out.estimates.extend(self._iterate(ch, i, final=True))
                continue
            for i in range(1 if ch.papers or all_iterations else last, last + 1):
                est = self._iterate(ch, i, final=all_iterations or i == last)
                if all_iterations or i == last:
                    out.estimates.extend(est)
            ch.done = last
        return out

    # -- calibration --------------------------------------------------------------------------------------------
    def _channel(self, vehicle: str, channel: int, out: Outputs) -> _Channel:
        key = (vehicle, channel)
        ch = self.channels.get(key)
        if ch is not None:
            self.channels.move_to_end(key)
        else:
            ch = self._bounded(self.channels, key, _Channel(vehicle, channel, self.config))
            fixed = self.config.fixed
            if fixed is not None:
                ch.cals[RANK_FLAGS] = Calibration(0, vehicle, channel, fixed.p0_dbm, fixed.d0_m, fixed.n,
                                                  fixed.sigma_db, 0, "manual")
                ch.active = ch.cals[RANK_FLAGS]
            fitted = self.loiter_cal.get(vehicle)
            if fitted is not None:
                self.loiter_cal.move_to_end(vehicle)
                cal = _for_channel(fitted, channel)
                out.calibrations.append(cal)
                ch.cals[RANK_LOITER] = cal
                ch.active = ch.cals[min(ch.cals)]
        return ch

    def _set_cal(self, ch: _Channel, rank: int, cal: Calibration) -> Outputs:
        ch.cals[rank] = cal
        best = ch.cals[min(ch.cals)]
        out = Outputs()
        if ch.active is not None and _same(best, ch.active):
            return out
        ch.active = best
        log.info("%s channel %d: calibration P0=%.1f dBm at %.0f m, n=%.2f (%s)", ch.vehicle, ch.channel,
                 best.p0_dbm, best.d0_m, best.n, best.source)
        for p in ch.papers.values():
            p.iterations.clear()
            p.best = None
        last = ch.track.n // self.config.every
        for i in range(1, last + 1):  # replay the iterations so far with this calibration
            est = self._iterate(ch, i, final=(i == last))
            if i == last:
                out.estimates.extend(est)
        ch.done = last
        return out

    def _on_beacon(self, s: RssiSample) -> Outputs:
        out = Outputs()
        beacon = self.config.beacon
        assert beacon is not None
        tr = self.beacons.get(s.vehicle)
        if tr is None:
            tr = self._bounded(self.beacons, s.vehicle, Track())
        else:
            self.beacons.move_to_end(s.vehicle)
        if s.vehicle in self.loiter_cal:
            return out  # fitted once: nothing more to learn from the beacon (and its track stops growing)
        if _far(tr, s):
            tr.far_run += 1
            if tr.far_run < RESTART_AFTER:
                raise Rejected("far_from_track", f"{s.vehicle} beacon channel {s.channel}: ({s.lat}, {s.lon}) is "
                                                 f"over {MAX_TRACK_RADIUS_M / 1e3:.0f} km from its track")
            tr = self._bounded(self.beacons, s.vehicle, Track())  # afresh from this sample
            self.restarted += 1
        tr.far_run = 0
        tr.append(s.t_ns, s.lat, s.lon, s.rel_alt_m, s.rssi_dbm)
        if tr.n % self.config.every != 0:
            return out
        lo = detect_first_loiter(tr.t_ns.astype(np.float64) * 1e-9, tr.x, tr.y, self.config.loiter)
        if lo is None:
            return out
        sl = slice(lo.start, lo.end)
        horiz = geodesic_distance_m(tr.lat[sl], tr.lon[sl], beacon.lat, beacon.lon)
        slant = np.hypot(horiz, tr.rel_alt_m[sl] - beacon.height_m)
        fit = fit_pathloss(slant, tr.rssi_dbm[sl], D0_M, self.config.n_prior)
        if not N_PLAUSIBLE[0] <= fit.n <= N_PLAUSIBLE[1]:
            log.warning("first-loiter n=%.2f is not plausible: n from the prior %.2f", fit.n, self.config.n_prior)
            fit = fit_pathloss(slant, tr.rssi_dbm[sl], D0_M, self.config.n_prior, min_log10_spread=np.inf)
        p0 = float(np.clip(fit.p0_dbm, -200.0, 50.0))
        fitted = Calibration(int(tr.t_ns[lo.end - 1]), s.vehicle, beacon.channel, p0, fit.d0_m, fit.n,
                             min(fit.sigma_db, 100.0), fit.n_samples, "first-loiter", fit.p0_se_db, fit.n_se,
                             fit.n_from_prior)
        self._bounded(self.loiter_cal, s.vehicle, fitted)
        log.info("%s first loiter: samples %d-%d, radius %.0f m, %.1f turns; P0=%.1f±%.1f dBm at %.0f m, n=%.2f%s",
                 s.vehicle, lo.start, lo.end, lo.radius_m, lo.turns, fit.p0_dbm, fit.p0_se_db, fit.d0_m, fit.n,
                 " (n from the prior: the loiter's ranges do not determine it)" if fit.n_from_prior
                 else f"±{fit.n_se:.2f}")
        for (veh, _c), ch in sorted(self.channels.items()):
            if veh == s.vehicle:
                cal = _for_channel(fitted, ch.channel)
                out.calibrations.append(cal)
                out.extend(self._set_cal(ch, RANK_LOITER, cal))
        return out

    # -- estimation ---------------------------------------------------------------------------------------------
    def _short_track(self, ch: _Channel) -> list[Estimate]:
        """Offline, a track shorter than one iteration (a team's per-stop averages: tens of readings): one estimate
        from all its readings, by the methods that keep no iteration history (paper's clustering is defined per
        iteration), once it has MIN_SHORT_TRACK readings."""
        if ch.track.n < MIN_SHORT_TRACK:
            return []
        methods = tuple(m for m in self.config.methods if not METHOD_TABLE[m].keeps_history)
        if ch.active is None and not _runs_uncalibrated(self.config):
            return []
        return self._iterate(ch, 1, final=True, n=ch.track.n, methods=methods)

    def _iterate(self, ch: _Channel, i: int, final: bool, n: int | None = None,
                 methods: Sequence[str] | None = None) -> list[Estimate]:
        """Iteration i of a channel on samples [0, n) (default n = i*every); an Estimate per method (default: the
        configured ones) when `final`. Without a calibration only the methods that need none (ml) run."""
        it = Iteration(ch, i, i * self.config.every if n is None else n, final, self.config)
        tr = ch.track
        ests: list[Estimate] = []
        for method in self.config.methods if methods is None else methods:
            spec = METHOD_TABLE[method]
            if spec.needs_calibration and it.cal is None:
                continue
            t0 = time.perf_counter()
            res = spec.fn(it, method)
            if res is None:
                continue
            assert tr.frame is not None
            if not (np.isfinite(res.x) and np.isfinite(res.y) and np.isfinite(res.error)
                    and np.hypot(res.x, res.y) < MAX_OFFSET_M):
                log.warning("%s channel %d %s: no usable solution at iteration %d", ch.vehicle, ch.channel, method, i)
                continue
            ests.append(self._estimate(it, method, res, (time.perf_counter() - t0) * 1e3))
        return ests

    def _estimate(self, it: Iteration, method: str, res: MethodResult, compute_ms: float) -> Estimate:
        """A method's result as the Estimate of the bus: back to WGS84, with ml's covariance and mirror."""
        ch, n = it.ch, it.n
        frame = ch.track.frame
        assert frame is not None
        lat, lon = frame.to_geodetic([res.x], [res.y])
        sol = res.solution
        mirror: tuple[float, float] | None = None
        if sol is not None and sol.ambiguous and sol.mirror_x is not None and sol.mirror_y is not None:
            mla, mlo = frame.to_geodetic([sol.mirror_x], [sol.mirror_y])
            if np.isfinite(mla[0]) and np.isfinite(mlo[0]):
                mirror = float(np.clip(mla[0], -90.0, 90.0)), float(mlo[0])
        reg = None if sol is None else sol.region
        cov_xy = None if sol is None else (sol.cov_xy if reg is None else reg.cov_xy)
        return Estimate(
            t_ns=int(ch.track.t_ns[n - 1]), vehicle=ch.vehicle, channel=ch.channel, site=self.config.site,
            method=method, lat=float(np.clip(lat[0], -90.0, 90.0)), lon=float(lon[0]), n_samples=n,
            iteration=int(res.iteration), iteration_error=float(res.error), n_nodes=int(res.n_nodes),
            p0_dbm=res.p0_dbm, d0_m=res.d0_m, n=res.n, compute_ms=compute_ms, calibration_source=res.source,
            cov_ee_m2=None if cov_xy is None else float(cov_xy[0, 0]),
            cov_en_m2=None if cov_xy is None else float(cov_xy[0, 1]),
            cov_nn_m2=None if cov_xy is None else float(cov_xy[1, 1]),
            radius95_m=None if sol is None else (sol.radius95_m if reg is None else reg.radius95_m),
            ambiguous=sol is not None and sol.ambiguous,
            mirror_lat=None if mirror is None else mirror[0], mirror_lon=None if mirror is None else mirror[1],
            region_area_m2=None if reg is None else reg.area95_m2,
            region_pieces=None if reg is None else reg.pieces,
            region_top_mass=None if reg is None else float(np.clip(reg.top_mass, 0.0, 1.0)),
            shadowing_corr_m=None if reg is None else reg.corr_m,
            region_places=None if reg is None else _places(frame, reg),
        )


def _places(frame: LocalFrame, reg: Region) -> tuple[RegionPlace, ...]:
    """The region's places (ml/region.Place, local m) in WGS84; a place whose centre does not convert is left out."""
    if not reg.places:
        return ()
    lat, lon = frame.to_geodetic([p.x for p in reg.places], [p.y for p in reg.places])
    return tuple(RegionPlace(lat=float(la), lon=float(lo), mass=float(np.clip(p.mass, 0.0, 1.0)),
                             radius_m=float(p.radius_m))
                 for la, lo, p in zip(lat, lon, reg.places, strict=True)
                 if np.isfinite(la) and np.isfinite(lo) and abs(la) <= 90.0 and np.isfinite(p.radius_m))


# -- the method table ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MethodResult:
    """One method's answer at one iteration: x, y local m; the iteration it comes from (paper: its best so far);
    error its fit's error (dB for ml, the method's own residual otherwise); n_nodes the points it used; the path
    loss (p0_dbm at d0_m, n) and calibration source it used; ml's full solution (covariance, mirror), else None."""

    x: float
    y: float
    iteration: int
    error: float
    n_nodes: int
    p0_dbm: float
    d0_m: float
    n: float
    source: str
    solution: MLSolution | None = None


class Iteration:
    """Iteration i of a channel: samples [0, n) of its track (n = i * every), the calibration in force, and the svd
    solution computed at most once (svd's answer, and ml's extra start)."""

    def __init__(self, ch: _Channel, i: int, n: int, final: bool, config: EngineConfig) -> None:
        tr = ch.track
        self.ch, self.i, self.n, self.final, self.config = ch, i, n, final, config
        self.cal = ch.active
        self.x, self.y, self.rssi = tr.x[:n], tr.y[:n], tr.rssi_dbm[:n]
        self.dz = tr.rel_alt_m[:n] - config.tx_height_m

    @cached_property
    def spread_ok(self) -> bool:
        """False for samples on a line: the side of the line is unknown (see paper.PaperParams)."""
        return bool(spread_ratio(self.x, self.y) >= self.config.paper.min_spread_ratio)

    @cached_property
    def svd(self) -> LinearSolution | None:
        """The svd solution with the calibration, or None without one or on a line."""
        cal = self.cal
        if cal is None or not self.spread_ok:
            return None
        return svd_estimate(self.x, self.y, self.dz, self.rssi, cal.p0_dbm, cal.d0_m, cal.n)


def _method_ml(it: Iteration, method: str) -> MethodResult | None:
    if not it.final:
        return None  # a pure function of the samples: no history to keep
    ch, cal, n = it.ch, it.cal, it.n
    tr = ch.track
    try:
        dt = np.diff(tr.t_ns[:n].astype(np.float64)) / 1e9  # float: no int64 overflow at any t_ns
        interval = float(np.median(dt)) if dt.size else None  # lag search only where it can matter
        svd = it.svd
        starts = [(svd.x, svd.y)] if svd is not None and np.isfinite(svd.x) and np.isfinite(svd.y) else []
        readings = Readings(it.x, it.y, it.dz, it.rssi, attitude_rad=tr.attitude_rad[:n], sample_interval_s=interval)
        options = FitOptions(d0_m=cal.d0_m if cal is not None else D0_M, region=it.config.posterior_region)
        sol = ml_estimate(readings, _ml_prior(cal, it.config.n_prior), options, starts=starts)
    except ValueError as exc:
        log.debug("%s channel %d ml: %s", ch.vehicle, ch.channel, exc)
        return None
    source = cal.source if cal is not None and cal.source != "self" else "ml-self"
    return MethodResult(sol.x, sol.y, it.i, sol.sigma_db, sol.n_used, sol.p0_dbm, sol.d0_m, sol.n, source, sol)


def _method_svd(it: Iteration, method: str) -> MethodResult | None:
    sol, cal = it.svd, it.cal
    if not it.final or sol is None or cal is None:
        return None
    return MethodResult(sol.x, sol.y, it.i, sol.residual, sol.n_nodes, cal.p0_dbm, cal.d0_m, cal.n, cal.source)


def _method_paper(it: Iteration, method: str) -> MethodResult | None:
    cal = it.cal
    assert cal is not None
    track = it.ch.papers[method]
    best = track.add(paper_iteration(it.x, it.y, it.dz, it.rssi, it.ch.dmax[it.i - 1], it.i,
                                     PathLoss(cal.p0_dbm, cal.d0_m, cal.n), track.params))
    if not it.final or best is None:
        return None
    return MethodResult(best.x, best.y, best.iteration, best.error, best.n_nodes, cal.p0_dbm, cal.d0_m, cal.n,
                        cal.source)


@dataclass(frozen=True)
class MethodSpec:
    """fn(iteration, method name) -> its result, or None (not at this iteration, or no solution);
    needs_calibration: skipped until a calibration exists; keeps_history: every iteration must be computed, in
    order (the paper's best-so-far), not only the final one."""

    fn: Callable[[Iteration, str], MethodResult | None]
    needs_calibration: bool
    keeps_history: bool


METHOD_TABLE: dict[str, MethodSpec] = {
    "ml": MethodSpec(_method_ml, needs_calibration=False, keeps_history=False),
    "svd": MethodSpec(_method_svd, needs_calibration=True, keeps_history=False),
    "paper": MethodSpec(_method_paper, needs_calibration=True, keeps_history=True),
    "paper-rms": MethodSpec(_method_paper, needs_calibration=True, keeps_history=True),
}
METHODS = tuple(METHOD_TABLE)


def check_sample(s: RssiSample) -> None:
    """Rejected unless the sample's time fits the tracks' int64 arrays (0..T_NS_MAX) and its position and reading
    are finite numbers on the globe (a frame may be centred anywhere on it, poles included)."""
    if not 0 <= s.t_ns <= T_NS_MAX:  # False for NaN too
        raise Rejected("bad_time", f"{s.vehicle} channel {s.channel}: t_ns {s.t_ns!r} outside 0..{T_NS_MAX}")
    if not (-90.0 <= s.lat <= 90.0 and -180.0 <= s.lon <= 180.0):  # False for NaN too
        raise Rejected("bad_position", f"{s.vehicle} channel {s.channel}: lat {s.lat!r}, lon {s.lon!r}")
    if not (math.isfinite(s.rel_alt_m) and math.isfinite(s.rssi_dbm)):
        raise Rejected("bad_reading", f"{s.vehicle} channel {s.channel}: rel_alt_m {s.rel_alt_m!r}, "
                                      f"rssi_dbm {s.rssi_dbm!r}")


def _near_rows(track: Track, lat: np.ndarray, lon: np.ndarray) -> tuple[np.ndarray, int, int]:
    """on_sample's far_from_track rule over many samples of one track at once: (indices of the samples the track
    ends with, restarts, samples rejected as far). Vectorised: O(N) per restart."""
    n = lat.size
    centre = None if track.frame is None else (track.frame.lat0, track.frame.lon0)
    kept: list[np.ndarray] = []
    restarts = rejected = 0
    exempt = -1  # rows up to here were fed again after a restart: on_sample counts them once, before it
    i = 0
    while i < n:
        if centre is None:  # a fresh track: its first sample is its centre
            centre = (float(lat[i]), float(lon[i]))
            kept.append(np.array([i]))
            i += 1
            continue
        far = np.asarray(haversine_m(centre[0], centre[1], lat[i:], lon[i:])) > MAX_TRACK_RADIUS_M
        idx = np.arange(far.size)
        run = idx - np.maximum.accumulate(np.where(~far, idx, -1))  # far samples in a row, ending at each
        hit = np.flatnonzero(far & (run >= RESTART_AFTER))
        end = far.size if hit.size == 0 else int(hit[0])  # the restart's own sample is not rejected
        counted = far[:end] & (i + idx[:end] > exempt)
        rejected += int(counted.sum())
        if hit.size == 0:
            kept.append(i + np.flatnonzero(~far))
            break
        k = i + end
        restarts += 1
        kept, centre = [], None
        exempt = k
        i = k - RESTART_AFTER + 1  # the run is fed again to the fresh track
    keep = np.concatenate(kept) if kept else np.zeros(0, dtype=np.intp)
    return keep, restarts, rejected


def _far(track: Track, s: RssiSample) -> bool:
    """Is the sample over MAX_TRACK_RADIUS_M from the track's first sample (its frame's centre)?"""
    fr = track.frame
    return fr is not None and float(haversine_m(fr.lat0, fr.lon0, s.lat, s.lon)) > MAX_TRACK_RADIUS_M


def attitude_rad(s: RssiSample) -> tuple[float, float, float] | None:
    """The sample's attitude in radians, or None when it has none (all three fields are needed)."""
    if s.roll_deg is None or s.pitch_deg is None or s.yaw_deg is None:
        return None
    return math.radians(s.roll_deg), math.radians(s.pitch_deg), math.radians(s.yaw_deg)


def _runs_uncalibrated(config: EngineConfig) -> bool:
    """Does any configured method run without a calibration (so an iteration is worth computing before one)?"""
    return any(not METHOD_TABLE[m].needs_calibration for m in config.methods)


def _ml_prior(cal: Calibration | None, n_prior: float) -> Prior:
    """A calibration is a prior for ml, not a constraint (it may be stale, or from another link); a self-calibration
    comes from these same samples, so it is no prior at all."""
    if cal is None or cal.source == "self":
        return weak_prior(n_prior)
    n_sd = max(cal.n_se or 0.0, CAL_N_SD) if not cal.n_from_prior else weak_prior(n_prior).n_sd
    return Prior(cal.p0_dbm, max(cal.p0_se_db or 0.0, CAL_P0_SD_DB), cal.n, n_sd)


def _for_channel(fitted: Calibration, channel: int) -> Calibration:
    return Calibration(fitted.t_ns, fitted.vehicle, channel, fitted.p0_dbm, fitted.d0_m, fitted.n, fitted.sigma_db,
                       fitted.n_samples, fitted.source, fitted.p0_se_db, fitted.n_se, fitted.n_from_prior)


def _same(a: Calibration, b: Calibration) -> bool:
    return (a.p0_dbm, a.d0_m, a.n, a.source) == (b.p0_dbm, b.d0_m, b.n, b.source)


__all__ = ["DEFAULT_METHOD", "MAX_TRACKS", "METHODS", "METHOD_TABLE", "Beacon", "EngineConfig", "Estimator",
           "FixedCalibration", "Iteration", "MethodResult", "MethodSpec", "Outputs", "Rejected", "check_sample"]

"""Run the estimator engine over a report's samples and keep everything a person needs to see, per channel."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from rssiloc.schemas.messages import Calibration, Estimate, TransmitterTruth
from rssiloc.services.estimator.engine import EngineConfig, Estimator
from rssiloc.services.estimator.loiter import Loiter, detect_first_loiter
from rssiloc.services.estimator.paper import Iteration, cluster_labels
from rssiloc.services.offline.estimate import self_calibrations
from rssiloc.services.offline.report.data import ReportInput
from rssiloc.services.offline.report.guidance import Guidance, guidance_by_vehicle
from rssiloc.services.runtime.geo.fence import Fence
from rssiloc.services.runtime.geo.frame import LocalFrame, haversine_m

Array = npt.NDArray[np.float64]


@dataclass
class ChannelView:
    """One target channel of one vehicle. x, y, rssi, t_s (N,) are its samples in `frame` (metres, dBm, s)."""

    vehicle: str
    channel: int
    frame: LocalFrame
    x: Array
    y: Array
    rssi: Array
    t_s: Array
    estimates: dict[str, list[Estimate]] = field(default_factory=dict)  # method -> one per iteration
    paper_iterations: dict[str, list[Iteration]] = field(default_factory=dict)  # each iteration's own solution
    paper_best: Iteration | None = None
    paper_labels: npt.NDArray[np.intp] | None = None  # K-means labels of samples [0, paper_best.n_samples)
    truth: TransmitterTruth | None = None

    def final(self, method: str) -> Estimate | None:
        its = self.estimates.get(method)
        return its[-1] if its else None

    def error_m(self, est: Estimate) -> float | None:
        if self.truth is None:
            return None
        return float(haversine_m(est.lat, est.lon, self.truth.lat, self.truth.lon))

    def local(self, lat: float, lon: float) -> tuple[float, float]:
        x, y = self.frame.to_local([lat], [lon])
        return float(x[0]), float(y[0])


@dataclass
class CalibrationRow:
    """One distinct calibration (by value: the same message recorded twice, e.g. from two estimators on one bus, or
    recorded and recomputed here, is one row) and where the report found it."""

    calibration: Calibration
    recorded: bool = False  # in the file
    computed: bool = False  # computed by this report's run of the engine

    @property
    def origin(self) -> str:
        return "recorded, recomputed here" if self.recorded and self.computed else \
            "recorded" if self.recorded else "computed here"


@dataclass
class Analysis:
    channels: list[ChannelView]
    calibrations: list[CalibrationRow]
    loiter: tuple[float, float, float] | None  # first loiter centre lat, lon and radius m
    methods: tuple[str, ...]  # the first is the primary method: drawn with its 95% region
    every: int  # samples per iteration
    guidance: dict[str, Guidance] = field(default_factory=dict)  # vehicle -> plans and commands, when recorded
    fence: Fence | None = None  # the planner's geofence: --fence FILE, else the recording's /map/fence

    @property
    def primary(self) -> str:
        return self.methods[0]


def calibration_rows(recorded: list[Calibration], computed: list[Calibration]) -> list[CalibrationRow]:
    """Distinct calibrations in first-seen order (recorded first), each with where it was found."""
    rows: dict[Calibration, CalibrationRow] = {}
    for cal in recorded:
        rows.setdefault(cal, CalibrationRow(cal)).recorded = True
    for cal in computed:
        rows.setdefault(cal, CalibrationRow(cal)).computed = True
    return list(rows.values())


def _loiter(inp: ReportInput) -> tuple[float, float, float] | None:
    """The first loiter of the whole track (all channels' sample positions of the first vehicle), lat/lon/radius."""
    if not inp.samples:
        return None
    vehicle = inp.samples[0].vehicle
    seen: set[int] = set()
    t, lat, lon = [], [], []
    for s in inp.samples:
        if s.vehicle == vehicle and s.t_ns not in seen:  # one position per scan, whatever the channel count
            seen.add(s.t_ns)
            t.append(s.t_ns / 1e9)
            lat.append(s.lat)
            lon.append(s.lon)
    order = np.argsort(t, kind="stable")
    la, lo, ts = np.asarray(lat)[order], np.asarray(lon)[order], np.asarray(t)[order]
    frame = LocalFrame(float(la[0]), float(lo[0]))
    x, y = frame.to_local(la, lo)
    found: Loiter | None = detect_first_loiter(ts, x, y)
    if found is None:
        return None
    c_lat, c_lon = frame.to_geodetic([found.cx], [found.cy])
    return float(c_lat[0]), float(c_lon[0]), found.radius_m


def analyse(inp: ReportInput, config: EngineConfig) -> Analysis:
    engine = Estimator(config)
    recorded = list(inp.calibrations)
    computed: list[Calibration] = []
    if config.fixed is None and not recorded and config.beacon is None:
        computed = self_calibrations(inp.samples, config)
    for cal in recorded + computed:
        engine.on_calibration(cal)
    per: dict[tuple[str, int], dict[str, list[Estimate]]] = {}
    for s in inp.samples:
        out = engine.on_sample(s)
        for est in out.estimates:
            per.setdefault((est.vehicle, est.channel), {}).setdefault(est.method, []).append(est)
        computed.extend(out.calibrations)
    truths = {t.channel: t for t in (inp.truth.transmitters if inp.truth else ()) if t.role == "target"}
    views = []
    for (vehicle, channel), state in sorted(engine.channels.items()):
        track = state.track
        if track.n == 0 or track.frame is None:
            continue
        view = ChannelView(vehicle, channel, track.frame, track.x.copy(), track.y.copy(), track.rssi_dbm.copy(),
                           track.t_ns.astype(float) / 1e9, per.get((vehicle, channel), {}), truth=truths.get(channel))
        view.paper_iterations = {m: list(track_.iterations) for m, track_ in state.papers.items()}
        paper = state.papers.get("paper") or next(iter(state.papers.values()), None)
        if paper is not None and paper.best is not None:
            best = paper.best
            view.paper_best = best
            n = best.n_samples
            view.paper_labels = cluster_labels(view.x[:n], view.y[:n], best.k, paper.params.seed,
                                               paper.params.n_init)
        views.append(view)
    return Analysis(views, calibration_rows(recorded, computed), _loiter(inp), config.methods, config.every,
                    guidance_by_vehicle(inp.plans, inp.commands, inp.acks), inp.fence)

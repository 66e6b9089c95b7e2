"""What a report is made from: samples, calibrations, recorded estimates and the truth, from an MCAP or a CSV."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rssiloc.schemas.messages import (
    Calibration,
    Estimate,
    GuidanceAck,
    GuidanceCommand,
    GuidancePlan,
    RssiSample,
    SimTruth,
    TransmitterTruth,
)
from rssiloc.schemas.validation import MessageError
from rssiloc.services.offline.loaders import load
from rssiloc.services.runtime.foxglove import topics
from rssiloc.services.runtime.foxglove.geojson_wire import geojson_text
from rssiloc.services.runtime.geo.fence import Fence, parse_fence
from rssiloc.services.runtime.recording import RecordingScan, read_recording


@dataclass
class ReportInput:
    """samples/calibrations as the offline estimator loads them; live_estimates and truth from a recording."""

    path: Path
    samples: list[RssiSample]
    calibrations: list[Calibration]
    rejected: dict[str, int]
    live_estimates: list[Estimate] = field(default_factory=list)
    truth: SimTruth | None = None
    plans: list[GuidancePlan] = field(default_factory=list)  # the planner's, from a recording (issue 15)
    commands: list[GuidanceCommand] = field(default_factory=list)
    acks: list[GuidanceAck] = field(default_factory=list)
    fence: Fence | None = None  # the geofence the recorder drew on /map/fence (`rssiloc recorder --fence`)


def truth_from_json(data: dict[str, Any], vehicle: str = "file") -> SimTruth:
    """The simulator's --truth JSON as a SimTruth."""
    def tx(t: dict[str, Any], role: str) -> TransmitterTruth:
        return TransmitterTruth(int(t["channel"]), role, float(t["lat"]), float(t["lon"]),
                                float(t.get("height_m", 0.0)), float(t.get("p0_dbm", -50.0)),
                                float(t.get("d0_m", 100.0)), float(t.get("n", 2.0)), float(t.get("sigma_db", 0.0)))

    txs = [tx(t, "target") for t in data.get("transmitters", [])]
    if data.get("beacon"):
        txs.append(tx(data["beacon"], "beacon"))
    loiter = data.get("loiter") or {}
    return SimTruth(int(data.get("t0_ns", 0)), vehicle, str(data.get("scenario", "unknown")),
                    int(data.get("seed", 0)), tuple(txs), loiter.get("lat"), loiter.get("lon"),
                    loiter.get("radius_m"), loiter.get("t_start_ns"), loiter.get("t_end_ns"))


def load_report_input(path: Path, truth_path: Path | None = None) -> ReportInput:
    """Load FILE (.csv or .mcap); the truth comes from `truth_path` if given, else from the recording if it has one."""
    loaded = load(path)
    result = ReportInput(path, loaded.samples, loaded.calibrations, dict(loaded.rejected))
    if path.suffix.lower() == ".mcap":
        for rec in read_recording(path, ["rssiloc/*/estimate/**", "rssiloc/*/truth", "rssiloc/*/guidance/*"]):
            try:
                msg = rec.message()
            except MessageError:
                result.rejected["bad_message"] = result.rejected.get("bad_message", 0) + 1
                continue
            if isinstance(msg, Estimate):
                result.live_estimates.append(msg)
            elif isinstance(msg, SimTruth):
                result.truth = msg
            elif isinstance(msg, GuidancePlan):
                result.plans.append(msg)
            elif isinstance(msg, GuidanceCommand):
                result.commands.append(msg)
            elif isinstance(msg, GuidanceAck):
                result.acks.append(msg)
        result.fence = recorded_fence(path, result.rejected)
    if truth_path is not None:
        result.truth = truth_from_json(json.loads(truth_path.read_text()))
    return result


def recorded_fence(path: Path, rejected: dict[str, int]) -> Fence | None:
    """The last geofence recorded on the map topic /map/fence (a foxglove.GeoJSON protobuf message), or None; one
    that does not parse as a fence is counted in `rejected` ("bad_fence") and left out."""
    fence = None
    for _schema, channel, _log, _pub, _seq, data in RecordingScan(path).messages():
        if channel.topic != topics.FENCE:
            continue
        try:
            fence = parse_fence(json.loads(geojson_text(data)))
        except (ValueError, TypeError, KeyError):  # the wire, the JSON or the fence (FenceError is a ValueError)
            rejected["bad_fence"] = rejected.get("bad_fence", 0) + 1
    return fence

"""The Foxglove layout of `rssiloc view` and of rssiloc recordings (deploy/foxglove-layout.json), built with
foxglove-sdk's layout types (foxglove.layouts), never hand-written JSON.

Left: the Map panel following the aircraft, with its track, every estimate (its fixes so far as dots), each
estimate's 95% region (the current one only), the first loiter, the truth, the planner's waypoints and the fence.
Right, top: RSSI against time for each channel; bottom: the 95% radius of each site's default-method (ml) estimate
against time (rssiloc.RegionStats, which has no null). Below the map: the latest Estimate message.

`python -m rssiloc.services.view.layout [--vehicle v1] [--channel 0 --channel 7] [--site gcs --site onboard]`
prints the layout for those ids (the defaults are the demo's: ingest names the simulated aircraft v1, the demo's
target is channel 0 and its beacon channel 7; it runs an estimator `gcs` and one `onboard`).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import foxglove.layouts as fl

from rssiloc.schemas import keys
from rssiloc.services.runtime.foxglove import topics

DEFAULT_METHOD = "ml"
SITE_COLORS = ("#d62728", "#1f77b4", "#2ca02c", "#9467bd")
CHANNEL_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")


def quoted(topic: str) -> str:
    """A topic in Foxglove's message path syntax: one not starting with '/' is written in double quotes."""
    return topic if topic.startswith("/") else '"' + topic.replace("\\", "\\\\").replace('"', '\\"') + '"'


def build_layout(vehicle: str = "v1", channels: Sequence[int] = (0, 7), sites: Sequence[str] = ("gcs", "onboard"),
                 method: str = DEFAULT_METHOD) -> fl.Layout:
    current = fl.MapTopicSettings(history_mode="none")  # a snapshot (track) or a region: only the latest counts
    topic_config = {topics.track(vehicle): current, topics.loiter(vehicle): current, topics.truth(vehicle): current,
                    topics.plan(vehicle): current, topics.FENCE: current,
                    topics.position(vehicle): fl.MapTopicSettings(history_mode="none", show_heading=True)}
    for ch in channels:
        for site in sites:
            topic_config[topics.estimate(vehicle, ch, site, method)] = fl.MapTopicSettings(
                history_mode="previous", point_display_mode="diamond")  # how the estimate converged
            topic_config[topics.region95(vehicle, ch, site, method)] = current
    map_panel = fl.MapPanel(title="map", config=fl.MapConfig(
        follow_topic=topics.position(vehicle), layer="map", zoom_level=15, topic_config=topic_config))
    rssi = fl.PlotPanel(title="RSSI (dBm) against time", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{quoted(keys.rssi(vehicle, ch))}.rssi_dbm", label=f"{vehicle} ch{ch} RSSI dBm",
                             color=CHANNEL_COLORS[i % len(CHANNEL_COLORS)], timestamp_method="receiveTime",
                             show_line=False)
               for i, ch in enumerate(channels)],
        show_legend=True, legend_display="top", x_axis_val="timestamp"))
    radius = fl.PlotPanel(title=f"95% radius (m) of the {method} estimate against time", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{topics.stats(vehicle, ch, site, method)}.radius95_m",
                             label=f"{site} ch{ch} r95 m", color=SITE_COLORS[j % len(SITE_COLORS)],
                             timestamp_method="receiveTime")
               for ch in channels for j, site in enumerate(sites)],
        min_y_value=0, show_legend=True, legend_display="top", x_axis_val="timestamp"))
    estimate = fl.RawMessagesPanel(title="latest estimate", config=fl.RawMessagesConfig(
        topic_path=quoted(keys.estimate(vehicle, channels[0], sites[0])) if channels and sites else None))
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=3, content=map_panel), fl.SplitItem(proportion=1, content=estimate)])),
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(content=rssi), fl.SplitItem(content=radius)])),
    ]))


def render(layout: fl.Layout) -> str:
    """The layout file's text (indented, one trailing newline: what deploy/foxglove-layout.json holds)."""
    return json.dumps(json.loads(layout.to_json()), indent=2) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rssiloc.services.view.layout", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--vehicle", default="v1")
    parser.add_argument("--channel", type=int, action="append", default=None)
    parser.add_argument("--site", action="append", default=None)
    parser.add_argument("--method", default=DEFAULT_METHOD)
    args = parser.parse_args(argv)
    try:
        layout = build_layout(args.vehicle, args.channel or (0, 7), args.site or ("gcs", "onboard"), args.method)
    except ValueError as exc:  # an id that is not a key chunk
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    sys.stdout.write(render(layout))
    return 0


if __name__ == "__main__":
    sys.exit(main())

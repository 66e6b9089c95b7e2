"""The report's pictures (matplotlib, no display): a map per channel and the error per iteration, as PNG and SVG.

The map is in local metres (east, north) centred on the channel's first sample, with a scale bar, a north arrow and
a graticule: parallels and meridians drawn where they are, latitude labelled on the right edge and longitude on the
top edge. On it: an optional basemap (tiles warped into the frame), the track coloured by RSSI, the first loiter,
the K-means clusters and kept nodes of the paper's best iteration (like the paper's Fig. 7), the primary method's
estimate per iteration (a faint path), its final estimate with its 95% region, the other methods' finals as lighter
markers, the planner's planned path and where each guidance command went (marked by the autopilot's answer), and the
truth. In the SVG, text stays text and the map's parts carry ids (`map-{vehicle}-ch{channel}-region95-{method}`,
`-estimate-{method}`, `-planned-path`, `-command-{seq}-{result}`, `-basemap`), so a browser can find them.
"""

from __future__ import annotations

import io
import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: never open a window

import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon
from matplotlib.transforms import ScaledTranslation

from rssiloc.schemas.messages import Estimate
from rssiloc.services.offline.report.analysis import Analysis, ChannelView
from rssiloc.services.offline.report.basemap import Basemap, choose_zoom, warp
from rssiloc.services.offline.report.graticule import edge_ticks, graticule
from rssiloc.services.offline.report.guidance import Guidance
from rssiloc.services.offline.report.region import region95
from rssiloc.services.runtime.geo.tiles import TileSource

log = logging.getLogger("rssiloc.report")

Array = npt.NDArray[np.float64]
METHOD_COLOURS = {"svd": "#d62728", "paper": "#1f77b4", "paper-rms": "#17becf", "ml": "#2ca02c"}
NICE_LENGTHS_M = (10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000, 20000)
RESULT_STYLE = {  # guidance command result -> marker, face colour, edge colour
    "accepted": ("^", "#2ca02c", "k"),
    "rejected": ("X", "#d62728", "k"),
    "timeout": ("s", "none", "#ff7f0e"),
    "not-sent": ("x", "#7f7f7f", "#7f7f7f"),
    "no-ack": ("o", "none", "#7f7f7f"),
}
BASEMAP_WIDTH_PX = 1100  # the warped basemap's width (the map is ~900 px wide at the PNG's 90 dpi)
LEGEND_PT = 10.0  # 12.5 px at the PNG's 90 dpi: readable at the 1,440 px figure (7 pt was ~9 px)
MIN_SPAN_M = 200.0
DPI = 90


def _colour(method: str) -> str:
    return METHOD_COLOURS.get(method, "#9467bd")


def map_id(view: ChannelView) -> str:
    """The SVG id prefix of a channel's map."""
    safe = re.sub(r"[^A-Za-z0-9_-]", "_", view.vehicle)
    return f"map-{safe}-ch{view.channel}"


@dataclass
class MapParts:
    """A channel map's geometry in its frame (metres): regions (method -> rings), guidance, limits."""

    regions: dict[str, list[tuple[Array, Array]]]
    region_kind: dict[str, str]
    guidance: Guidance | None
    xlim: tuple[float, float]
    ylim: tuple[float, float]
    fence: list[tuple[Array, Array]] = field(default_factory=list)  # the fence ring first, then its no-go zones


def _local_xy(view: ChannelView, lat: Array, lon: Array) -> tuple[Array, Array]:
    return view.frame.to_local(lat, lon)


def map_parts(view: ChannelView, analysis: Analysis) -> MapParts:
    regions: dict[str, list[tuple[Array, Array]]] = {}
    kinds: dict[str, str] = {}
    xs: list[Array] = [view.x]
    ys: list[Array] = [view.y]
    final = view.final(analysis.primary)
    if final is not None:
        region = region95(final)
        if region is not None:
            regions[analysis.primary] = [_local_xy(view, lat, lon) for lat, lon in region.rings]
            kinds[analysis.primary] = region.kind
    for rings in regions.values():
        for rx, ry in rings:
            xs.append(rx)
            ys.append(ry)
    for its in view.estimates.values():
        pts = [view.local(e.lat, e.lon) for e in its]
        xs.append(np.array([p[0] for p in pts]))
        ys.append(np.array([p[1] for p in pts]))
    if view.truth is not None:
        tx, ty = view.local(view.truth.lat, view.truth.lon)
        xs.append(np.array([tx]))
        ys.append(np.array([ty]))
    if analysis.loiter is not None:
        cx, cy = view.local(analysis.loiter[0], analysis.loiter[1])
        r = analysis.loiter[2]
        xs.append(np.array([cx - r, cx + r]))
        ys.append(np.array([cy - r, cy + r]))
    guidance = analysis.guidance.get(view.vehicle)
    if guidance is not None:
        lat = [c.command.lat for c in guidance.commands]
        lon = [c.command.lon for c in guidance.commands]
        plan = guidance.latest_plan
        if plan is not None:
            lat += [w.lat for w in plan.waypoints]
            lon += [w.lon for w in plan.waypoints]
        if lat:
            gx, gy = _local_xy(view, np.array(lat), np.array(lon))
            xs.append(gx)
            ys.append(gy)
    fence = [] if analysis.fence is None else [_local_xy(view, ring[:, 1], ring[:, 0])
                                               for ring in analysis.fence.rings_lonlat]
    for fx, fy in fence:
        xs.append(fx)
        ys.append(fy)
    ax_ = np.concatenate(xs)
    ay_ = np.concatenate(ys)
    ok = np.isfinite(ax_) & np.isfinite(ay_)
    x0, x1, y0, y1 = float(ax_[ok].min()), float(ax_[ok].max()), float(ay_[ok].min()), float(ay_[ok].max())
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    half_x = max(0.5 * (x1 - x0) * 1.08, MIN_SPAN_M / 2)
    half_y = max(0.5 * (y1 - y0) * 1.08, MIN_SPAN_M / 2)
    return MapParts(regions, kinds, guidance, (cx - half_x, cx + half_x), (cy - half_y, cy + half_y), fence)


def _scale_bar(ax: Axes, xlim: tuple[float, float], ylim: tuple[float, float]) -> None:
    x0, x1 = xlim
    y0, y1 = ylim
    target = (x1 - x0) / 5
    length = max((n for n in NICE_LENGTHS_M if n <= target), default=NICE_LENGTHS_M[0])
    bx, by = x0 + 0.05 * (x1 - x0), y0 + 0.05 * (y1 - y0)
    ax.plot([bx, bx + length], [by, by], color="k", lw=3, solid_capstyle="butt", zorder=9)
    label = f"{length / 1000:g} km" if length >= 1000 else f"{length} m"
    ax.text(bx + length / 2, by + 0.015 * (y1 - y0), label, ha="center", va="bottom", fontsize=8, zorder=9,
            bbox={"facecolor": "white", "alpha": 0.6, "edgecolor": "none", "pad": 1})


def _north_arrow(ax: Axes) -> None:
    ax.annotate("N", xy=(0.95, 0.95), xytext=(0.95, 0.84), xycoords="axes fraction", ha="center", va="center",
                fontsize=10, fontweight="bold", arrowprops={"arrowstyle": "-|>", "color": "k", "lw": 1.5}, zorder=9)


def _graticule(ax: Axes, view: ChannelView, parts: MapParts) -> None:
    lines = graticule(view.frame, parts.xlim, parts.ylim)
    for line in lines:
        ax.plot(line.x, line.y, color="#555555", lw=0.6, alpha=0.6, ls="-", zorder=1,
                gid=f"{map_id(view)}-graticule-{line.kind}")
    top = ax.secondary_xaxis("top")
    ticks = edge_ticks(lines, parts.xlim, parts.ylim, "lon")
    top.set_xticks([p for p, _ in ticks], [label for _, label in ticks], fontsize=8)
    right = ax.secondary_yaxis("right")
    ticks = edge_ticks(lines, parts.xlim, parts.ylim, "lat")
    right.set_yticks([p for p, _ in ticks], [label for _, label in ticks], fontsize=8)


def _basemap(ax: Axes, view: ChannelView, parts: MapParts, tiles: TileSource) -> Basemap | None:
    zoom = choose_zoom(view.frame, parts.xlim, parts.ylim, BASEMAP_WIDTH_PX, tiles.min_zoom, tiles.max_zoom)
    bm = warp(view.frame, parts.xlim, parts.ylim, BASEMAP_WIDTH_PX, zoom, tiles.tile)
    if bm.tiles_used == 0:
        log.warning("%s: no basemap tile could be had (zoom %d, %d missing): the map is drawn without one",
                    map_id(view), zoom, bm.tiles_missing)
        return None
    ax.imshow(bm.image, extent=bm.extent, origin="upper", zorder=0, interpolation="bilinear",
              gid=f"{map_id(view)}-basemap")
    ax.text(0.995, 0.005, tiles.attribution, transform=ax.transAxes, ha="right", va="bottom", fontsize=7, zorder=9,
            bbox={"facecolor": "white", "alpha": 0.7, "edgecolor": "none", "pad": 1})
    return bm


def _estimate_label(view: ChannelView, method: str, est: Estimate) -> str:
    err = view.error_m(est)
    bits = [f"{err:.0f} m" if err is not None else ""]
    if est.radius95_m is not None:
        bits.append(f"r95 {est.radius95_m:.0f} m")
    inner = ", ".join(b for b in bits if b)
    return f"{method} ({inner})" if inner else method


def _guidance(ax: Axes, view: ChannelView, guidance: Guidance) -> None:
    prefix = map_id(view)
    plan = guidance.latest_plan
    if plan is not None:
        px, py = _local_xy(view, np.array([w.lat for w in plan.waypoints]), np.array([w.lon for w in plan.waypoints]))
        ax.plot(px, py, "--D", color="#e377c2", lw=2, ms=5, mec="k", mew=0.6, zorder=7, gid=f"{prefix}-planned-path",
                label=f"planned path ({len(plan.waypoints)} waypoints, {plan.state})")
    if guidance.commands:
        lat = np.array([c.command.lat for c in guidance.commands])
        lon = np.array([c.command.lon for c in guidance.commands])
        cx, cy = _local_xy(view, lat, lon)
        ax.plot(cx, cy, ":", color="#444444", lw=1, zorder=7, gid=f"{prefix}-commands")
        seen: set[str] = set()
        for i, c in enumerate(guidance.commands):
            marker, face, edge = RESULT_STYLE.get(c.result, RESULT_STYLE["no-ack"])
            label = None if c.result in seen else f"command: {c.result}"
            seen.add(c.result)
            ax.plot(cx[i], cy[i], marker, ms=9, mfc=face, mec=edge, mew=1.2, zorder=8, label=label,
                    gid=f"{prefix}-command-{c.command.seq}-{c.result}")
            ax.annotate(str(c.command.seq), (cx[i], cy[i]), xytext=(5, 5), textcoords="offset points", fontsize=7,
                        zorder=8)


def draw_map(ax: Axes, view: ChannelView, analysis: Analysis, tiles: TileSource | None = None) -> None:
    """The channel's map on `ax` (the module docstring's parts), in the order they are drawn."""
    prefix = map_id(view)
    parts = map_parts(view, analysis)
    if tiles is not None:
        _basemap(ax, view, parts, tiles)
    _graticule(ax, view, parts)
    _track(ax, view, prefix)
    _fence(ax, parts, prefix)
    if analysis.loiter is not None:
        lat, lon, radius = analysis.loiter
        cx, cy = view.local(lat, lon)
        ax.add_patch(Circle((cx, cy), radius, fill=False, ls="--", color="orange", lw=1.5, zorder=3,
                            label="first loiter"))
    _paper_nodes(ax, view)
    _other_finals(ax, view, analysis, prefix)
    _primary(ax, view, analysis, parts, prefix)
    if parts.guidance is not None:
        _guidance(ax, view, parts.guidance)
    if view.truth is not None:
        tx, ty = view.local(view.truth.lat, view.truth.lon)
        ax.plot(tx, ty, "*", color="gold", ms=18, mec="k", zorder=9, label="truth")
    _frame(ax, view, parts)


def _track(ax: Axes, view: ChannelView, prefix: str) -> None:
    """The samples coloured by RSSI, and their colour bar beside the map."""
    track = ax.scatter(view.x, view.y, c=view.rssi, s=6, cmap="viridis", zorder=2, linewidths=0, rasterized=True,
                       gid=f"{prefix}-track")
    # beside the map's box whatever its aspect: 80 pt right of its right edge (room for the latitude labels)
    beside = ax.transAxes + ScaledTranslation(80 / 72, 0, ax.figure.dpi_scale_trans)
    cax = ax.inset_axes((1.0, 0.1, 0.025, 0.8), transform=beside)
    ax.figure.colorbar(track, cax=cax, label=f"RSSI ch {view.channel} (dBm)")


def _fence(ax: Axes, parts: MapParts, prefix: str) -> None:
    """The fence's boundary (solid) and its no-go zones (dashed)."""
    for i, (fx, fy) in enumerate(parts.fence):
        ax.plot(fx, fy, "-" if i == 0 else "--", color="#d62728" if i else "#222222", lw=1.6, zorder=3,
                label=("fence" if i == 0 else "no-go zone") if i <= 1 else None, gid=f"{prefix}-fence-{i}")


def _paper_nodes(ax: Axes, view: ChannelView) -> None:
    """The paper's best iteration: its K-means clusters and the nodes it kept."""
    best = view.paper_best
    if best is not None and view.paper_labels is not None:
        n = best.n_samples
        ax.scatter(view.x[:n], view.y[:n], c=view.paper_labels % 20, cmap="tab20", s=14, alpha=0.25, zorder=1.5,
                   linewidths=0, rasterized=True)
        nodes = best.node_index
        ax.scatter(view.x[nodes], view.y[nodes], s=40, facecolors="none", edgecolors="k", lw=1.2, zorder=4,
                   label=f"paper: kept nodes ({best.n_nodes} of K={best.k}, iteration {best.iteration})")


def _other_finals(ax: Axes, view: ChannelView, analysis: Analysis, prefix: str) -> None:
    """Each other method's final estimate, a lighter marker."""
    for method, its in view.estimates.items():
        if method == analysis.primary:
            continue
        x, y = view.local(its[-1].lat, its[-1].lon)
        ax.plot(x, y, "o", color=_colour(method), ms=7, alpha=0.5, mec="white", mew=1, zorder=5,
                label=_estimate_label(view, method, its[-1]), gid=f"{prefix}-estimate-{method}")


def _primary(ax: Axes, view: ChannelView, analysis: Analysis, parts: MapParts, prefix: str) -> None:
    """The primary method: its 95% region, its estimate per iteration (a faint path), its final estimate and, when
    that is ambiguous, the mirror candidate."""
    primary = view.estimates.get(analysis.primary)
    if not primary:
        return
    colour = _colour(analysis.primary)
    for i, (rx, ry) in enumerate(parts.regions.get(analysis.primary, [])):
        kind = parts.region_kind[analysis.primary]
        ax.add_patch(Polygon(np.column_stack([rx, ry]), closed=True, facecolor=colour, alpha=0.22,
                             edgecolor=colour, lw=1.8, zorder=6,
                             label=f"{analysis.primary} 95% region ({kind})" if i == 0 else None,
                             gid=f"{prefix}-region95-{analysis.primary}" + ("-mirror" if i else "")))
    pts = np.array([view.local(e.lat, e.lon) for e in primary])
    ax.plot(pts[:, 0], pts[:, 1], "-", color=colour, alpha=0.4, lw=1, zorder=6)
    final = primary[-1]
    ax.plot(pts[-1, 0], pts[-1, 1], "o", color=colour, ms=11, mec="k", mew=1.5, zorder=8,
            label=_estimate_label(view, analysis.primary, final), gid=f"{prefix}-estimate-{analysis.primary}")
    if final.ambiguous and final.mirror_lat is not None and final.mirror_lon is not None:
        mx, my = view.local(final.mirror_lat, final.mirror_lon)
        ax.plot(mx, my, "o", mfc="none", mec=colour, ms=11, mew=2, zorder=8,
                label=f"{analysis.primary}: mirror candidate (ambiguous)")


def _frame(ax: Axes, view: ChannelView, parts: MapParts) -> None:
    """The map's extent, axis labels, title, legend (under the map), scale bar and north arrow."""
    ax.set_xlim(*parts.xlim)
    ax.set_ylim(*parts.ylim)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("east of the first sample (m)")
    ax.set_ylabel("north of the first sample (m)")
    ax.set_title(f"{view.vehicle} channel {view.channel}: {view.x.size} samples", pad=20)
    below = ax.transAxes + ScaledTranslation(0, -34 / 72, ax.figure.dpi_scale_trans)  # under the x label
    ax.legend(loc="upper left", bbox_to_anchor=(0.0, 0.0), bbox_transform=below, ncol=3, fontsize=LEGEND_PT,
              framealpha=0.85)
    _scale_bar(ax, parts.xlim, parts.ylim)
    _north_arrow(ax)


def draw_iterations(ax: Axes, view: ChannelView, every: int) -> None:
    """Error to the truth (or, without truth, the method's iteration error) at each iteration, per method: the
    published estimate (solid; for the paper's methods the best iteration so far) and, dotted, the paper's own
    solution of that iteration."""
    for method, its in view.estimates.items():
        iters = [e.n_samples // every for e in its]
        if view.truth is not None:
            values = [view.error_m(e) or 0.0 for e in its]
        else:
            values = [e.iteration_error or 0.0 for e in its]
        ax.plot(iters, values, ".-", color=_colour(method), label=f"{method} (published)")
        own = view.paper_iterations.get(method)
        if own and view.truth is not None:
            tx, ty = view.local(view.truth.lat, view.truth.lon)
            ax.plot([it.iteration for it in own], [float(np.hypot(it.x - tx, it.y - ty)) for it in own], ":",
                    color=_colour(method), alpha=0.7, label=f"{method} (that iteration)")
    ax.set_xlabel(f"iteration ({every} samples each)")
    ax.set_ylabel("error to truth (m)" if view.truth is not None else "iteration error")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=LEGEND_PT)
    ax.set_title("estimate per iteration")


def render(analysis: Analysis, png: Path, tiles: TileSource | None = None) -> str:
    """Draw the figure, write it to `png`, and return it as SVG markup (text as text) for the HTML page."""
    rows = max(1, len(analysis.channels))
    with plt.rc_context({"svg.fonttype": "none", "svg.hashsalt": "rssiloc-report"}):
        fig: Figure = plt.figure(figsize=(16, 8.5 * rows), layout="constrained")
        grid = fig.add_gridspec(rows, 3)
        for i, view in enumerate(analysis.channels):
            draw_map(fig.add_subplot(grid[i, :2]), view, analysis, tiles)
            draw_iterations(fig.add_subplot(grid[i, 2]), view, analysis.every)
        if not analysis.channels:
            fig.text(0.5, 0.5, "no target channel has enough samples for an estimate", ha="center")
        fig.savefig(png, dpi=DPI)
        buf = io.StringIO()
        fig.savefig(buf, format="svg", dpi=DPI)
        plt.close(fig)
    text = buf.getvalue()
    return text[text.index("<svg"):]

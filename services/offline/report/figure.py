"""The report's pictures (matplotlib, no display): a map per channel and the error per iteration.

The map is in local metres (east, north) centred on the channel's first sample, with a scale bar and a north arrow:
the track coloured by RSSI, the first loiter, the K-means clusters and kept nodes of the paper's best iteration
(like the paper's Fig. 7), every method's estimate per iteration (a faint path) and final (a marker), and the truth.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: never open a window

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from rssiloc.services.offline.report.analysis import Analysis, ChannelView

METHOD_COLOURS = {"svd": "#d62728", "paper": "#1f77b4", "paper-rms": "#17becf", "ml": "#2ca02c"}
NICE_LENGTHS_M = (10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000, 20000)


def _colour(method: str) -> str:
    return METHOD_COLOURS.get(method, "#9467bd")


def _scale_bar(ax: Axes) -> None:
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    target = (x1 - x0) / 5
    length = max((n for n in NICE_LENGTHS_M if n <= target), default=NICE_LENGTHS_M[0])
    bx, by = x0 + 0.05 * (x1 - x0), y0 + 0.05 * (y1 - y0)
    ax.plot([bx, bx + length], [by, by], color="k", lw=3, solid_capstyle="butt")
    label = f"{length / 1000:g} km" if length >= 1000 else f"{length} m"
    ax.text(bx + length / 2, by + 0.015 * (y1 - y0), label, ha="center", va="bottom", fontsize=8)


def _north_arrow(ax: Axes) -> None:
    ax.annotate("N", xy=(0.95, 0.95), xytext=(0.95, 0.84), xycoords="axes fraction", ha="center", va="center",
                fontsize=10, fontweight="bold", arrowprops={"arrowstyle": "-|>", "color": "k", "lw": 1.5})


def draw_map(ax: Axes, view: ChannelView, analysis: Analysis) -> None:
    track = ax.scatter(view.x, view.y, c=view.rssi, s=6, cmap="viridis", zorder=2, linewidths=0)
    plt.colorbar(track, ax=ax, label=f"RSSI ch {view.channel} (dBm)", shrink=0.8)
    if analysis.loiter is not None:
        lat, lon, radius = analysis.loiter
        cx, cy = view.local(lat, lon)
        ax.add_patch(plt.Circle((cx, cy), radius, fill=False, ls="--", color="orange", lw=1.5, zorder=3,
                                label="first loiter"))
    best = view.paper_best
    if best is not None and view.paper_labels is not None:
        n = best.n_samples
        ax.scatter(view.x[:n], view.y[:n], c=view.paper_labels % 20, cmap="tab20", s=14, alpha=0.25, zorder=1,
                   linewidths=0)
        nodes = best.node_index
        ax.scatter(view.x[nodes], view.y[nodes], s=40, facecolors="none", edgecolors="k", lw=1.2, zorder=4,
                   label=f"paper: kept nodes ({best.n_nodes} of K={best.k}, iteration {best.iteration})")
    for method, its in view.estimates.items():
        pts = np.array([view.local(e.lat, e.lon) for e in its])
        colour = _colour(method)
        ax.plot(pts[:, 0], pts[:, 1], "-", color=colour, alpha=0.35, lw=1, zorder=5)
        err = view.error_m(its[-1])
        label = f"{method} ({err:.0f} m)" if err is not None else method
        ax.plot(pts[-1, 0], pts[-1, 1], "o", color=colour, ms=9, mec="k", zorder=6, label=label)
    if view.truth is not None:
        tx, ty = view.local(view.truth.lat, view.truth.lon)
        ax.plot(tx, ty, "*", color="gold", ms=18, mec="k", zorder=7, label="truth")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{view.vehicle} channel {view.channel}: {view.x.size} samples")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=7, framealpha=0.85)
    ax.autoscale_view()
    _scale_bar(ax)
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
    ax.legend(fontsize=8)
    ax.set_title("estimate per iteration")


def render(analysis: Analysis, path: Path) -> Path:
    rows = max(1, len(analysis.channels))
    fig: Figure = plt.figure(figsize=(15, 7 * rows))
    grid = fig.add_gridspec(rows, 3)
    for i, view in enumerate(analysis.channels):
        draw_map(fig.add_subplot(grid[i, :2]), view, analysis)
        draw_iterations(fig.add_subplot(grid[i, 2]), view, analysis.every)
    if not analysis.channels:
        fig.text(0.5, 0.5, "no target channel has enough samples for an estimate", ha="center")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path

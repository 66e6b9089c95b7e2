"""The report page: one self-contained HTML file (the PNG embedded), readable without a network."""

from __future__ import annotations

import base64
import html
from pathlib import Path

from rssiloc.services.offline.report.analysis import Analysis
from rssiloc.services.offline.report.data import ReportInput


def _table(head: list[str], rows: list[list[str]], ident: str) -> str:
    th = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f'<table id="{ident}"><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>'


def error_rows(analysis: Analysis) -> list[list[str]]:
    rows = []
    for view in analysis.channels:
        for method in analysis.methods:
            est = view.final(method)
            if est is None:
                continue
            err = view.error_m(est)
            rows.append([str(view.channel), method, f"{est.lat:.7f}", f"{est.lon:.7f}",
                         "—" if err is None else f"{err:.1f}", str(est.iteration), str(est.n_nodes),
                         str(est.n_samples), f"{est.calibration_source} (P0 {est.p0_dbm:.1f} dBm @ {est.d0_m:.0f} m,"
                         f" n {est.n:.2f})"])
    return rows


def render_html(inp: ReportInput, analysis: Analysis, png: Path, out: Path) -> Path:
    image = base64.b64encode(png.read_bytes()).decode()
    cal_rows = [[str(c.channel), c.source, f"{c.p0_dbm:.1f}", f"{c.d0_m:.0f}", f"{c.n:.2f}", f"{c.sigma_db:.1f}",
                 str(c.n_samples), "prior" if c.n_from_prior else "fitted"] for c in analysis.calibrations]
    loiter = ("none detected" if analysis.loiter is None else
              f"centre {analysis.loiter[0]:.6f}, {analysis.loiter[1]:.6f}, radius {analysis.loiter[2]:.0f} m")
    truth = "none (pass --truth truth.json, or record the simulator's truth key)" if inp.truth is None else \
        f"{inp.truth.scenario} seed {inp.truth.seed}"
    rejected = ", ".join(f"{k} {v}" for k, v in sorted(inp.rejected.items())) or "none"
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>rssiloc report: {html.escape(inp.path.name)}</title>
<style>body{{font-family:sans-serif;margin:2em;max-width:1400px}} table{{border-collapse:collapse;margin:1em 0}}
td,th{{border:1px solid #ccc;padding:4px 8px;text-align:right}} th{{background:#f3f3f3}} img{{max-width:100%}}</style>
</head><body>
<h1>rssiloc report — {html.escape(inp.path.name)}</h1>
<p>{len(inp.samples)} samples ({html.escape(rejected)} rejected); truth: {html.escape(truth)};
first loiter: {html.escape(loiter)}.</p>
<h2>Estimates</h2>
{_table(["channel", "method", "lat", "lon", "error m", "iteration", "nodes", "samples", "calibration"],
        error_rows(analysis), "estimates")}
<h2>Calibration</h2>
{_table(["channel", "source", "P0 dBm", "d0 m", "n", "sigma dB", "samples", "n"], cal_rows, "calibration")
 if cal_rows else
 "<p>none recorded; the estimates above say which calibration they used</p>"}
<h2>Map</h2>
<p>Local metres east/north of each channel's first sample. Colour: RSSI. Dashed orange: the first loiter. Faint
colours: the K-means clusters of the paper's best iteration; black rings: its kept nodes (strongest sample of each
cluster with more than R_thresh members). Lines: each method's estimate per iteration; dots: final. Star: truth.</p>
<img alt="map of the flight and estimates" src="data:image/png;base64,{image}">
</body></html>
"""
    out.write_text(page, encoding="utf-8")
    return out

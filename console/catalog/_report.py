"""``mipexo trials report ID``: one trial on one page (HTML with inline SVG) and one picture (PNG).

Angle and τ_h against time with the gain changes and events of the recording
on the timeline; the same per gait cycle (every cycle, first light to last
dark, and the mean); the metrics and a per-cycle table.  Read from the .rrd
(:func:`console.catalog.read_trial`), the row from the catalogue.
"""

from __future__ import annotations

import html
import json
import os
from pathlib import Path

import numpy as np

from ._curves import cycle_curves
from ._figure import Line, Marker, Panel, png, svg
from ._rrd import TrialData

__all__ = ["report_panels", "write_report"]

GREY, BLUE, ORANGE, RED = (150, 150, 150), (31, 119, 180), (255, 127, 14), (214, 39, 40)


def _markers(data: TrialData) -> list[Marker]:
    out = []
    for t, entity, text in data.logs:
        if entity == "gains":
            out.append(Marker(t, text.split(" (at ")[0], (44, 160, 44)))
        elif entity == "events" and not text.startswith("[trial]"):
            out.append(Marker(t, text, RED if "[fault]" in text else (100, 100, 100)))
    return out


def _shade(k: int, n: int, base: tuple[int, int, int]) -> tuple[int, int, int]:
    s = 0.25 + 0.75 * (k / max(1, n - 1))
    return tuple(int(255 - s * (255 - c)) for c in base)  # type: ignore[return-value]


def report_panels(data: TrialData) -> list[Panel]:
    """The six panels of the report: angles(t), tau_h(t); angle, tau_h and error per gait cycle; per-cycle RMSE and RMS tau_h."""
    c = data.columns
    t = c.get("t", np.zeros(0))
    marks = _markers(data)
    p1 = Panel("angles", "t (s)", "rad", [Line(t, c["theta_h"], GREY, "theta_h (pilot)", 2.0), Line(t, c["theta"], BLUE, "theta (exoskeleton)"), Line(t, c["theta_hat"], ORANGE, "theta_hat (predicted)", 1.2, True)], marks)
    p2 = Panel("interaction torque tau_h", "t (s)", "N m", [Line(t, c["tau_h"], RED, "tau_h")], marks)
    cur = cycle_curves(data)
    ph = np.asarray(cur["phase"], float)
    n = len(cur["cycles"])
    f = lambda v: np.asarray([np.nan if x is None else x for x in v], float)  # noqa: E731
    err = [Line(ph, f(cy["error"]), _shade(k, n, BLUE), "", 1.0) for k, cy in enumerate(cur["cycles"]) if "error" in cy]
    tau = [Line(ph, f(cy["tau_h"]), _shade(k, n, RED), "", 1.0) for k, cy in enumerate(cur["cycles"]) if "tau_h" in cy]
    if cur["mean"]:
        err.append(Line(ph, f(cur["mean"]["error"]), (0, 0, 0), f"mean of {n} cycles", 2.0))
        tau.append(Line(ph, f(cur["mean"]["tau_h"]), (0, 0, 0), f"mean of {n} cycles", 2.0))
    ang = [Line(ph, f(cy["theta"]), _shade(k, n, BLUE), "", 1.0) for k, cy in enumerate(cur["cycles"]) if "theta" in cy]
    if cur["mean"]:
        ang.append(Line(ph, f(cur["mean"]["theta_h"]), GREY, "theta_h, mean", 2.0, True))
    p3 = Panel("angle theta per gait cycle (first light, last dark)", "gait phase", "rad", ang)
    p4 = Panel("tau_h per gait cycle", "gait phase", "N m", tau)
    p5 = Panel("tracking error theta_h - theta per gait cycle", "gait phase", "rad", err)
    k = np.arange(1, n + 1, dtype=float)
    rms = lambda key: np.asarray([np.sqrt(np.nanmean(f(cy[key]) ** 2)) if key in cy else np.nan for cy in cur["cycles"]])  # noqa: E731
    p6 = Panel("per cycle: RMSE (rad, x1000) and RMS tau_h (N m)", "gait cycle", "", [Line(k, 1e3 * rms("error"), BLUE, "RMSE x1000"), Line(k, rms("tau_h"), RED, "RMS tau_h")])
    return [p1, p2, p3, p4, p5, p6]


def _table(rows: list[tuple], head: tuple | None = None) -> str:
    h = "" if head is None else "<tr>" + "".join(f"<th>{html.escape(str(x))}</th>" for x in head) + "</tr>"
    cell = lambda v: f"{v:.4g}" if isinstance(v, float) else html.escape("—" if v is None else str(v))  # noqa: E731
    return "<table>" + h + "".join("<tr>" + "".join(f"<td>{cell(v)}</td>" for v in r) + "</tr>" for r in rows) + "</table>"


def write_report(trial: dict, data: TrialData, out: str | os.PathLike, *, formats: tuple[str, ...] = ("html", "png")) -> list[Path]:
    """Write ``<out>.html`` and/or ``<out>.png`` for ``trial`` (a catalogue row with details); returns the paths."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    panels = report_panels(data)
    written = []
    if "png" in formats:
        p = out.with_suffix(".png")
        png(panels, p)
        written.append(p)
    if "html" in formats:
        m = trial.get("metrics") or {}
        scalars = [(k, v) for k, v in m.items() if isinstance(v, (int, float))]
        cycles = [(i + 1, c.get("start"), c.get("end"), c.get("rmse"), c.get("tau_h_rms"), c.get("tau_h_peak")) for i, c in enumerate(m.get("cycles", []))]
        gains = [(c["source"], c["name"], c["old"], c["new"]) for c in trial.get("gain_changes", [])]
        events = [(e["kind"], e["source"], e["text"]) for e in trial.get("events", [])]
        files = [(f["kind"], Path(f["path"]).name, f["bytes"], f["sha256"]) for f in trial.get("files", [])]
        about = {k: trial.get(k) for k in ("id", "status", "subject", "session_id", "leg", "plant", "controller", "controllers", "predictor", "pilot", "predictor_start", "warm_start_from", "gain_preset", "duration", "stop_reason", "notes")}
        doc = f"""<!doctype html><html><head><meta charset="utf-8"><title>trial {html.escape(trial['id'])}</title>
<style>body{{font:14px sans-serif;margin:1em 2em}} table{{border-collapse:collapse;margin:.4em 0}} td,th{{border:1px solid #ddd;padding:2px 8px;text-align:left}}</style></head><body>
<h1>Trial {html.escape(trial['id'])}</h1>
{_table([(k, json.dumps(v) if isinstance(v, (list, dict)) else v) for k, v in about.items()])}
{svg(panels)}
<h2>Metrics (from the recording)</h2>{_table(scalars, ("metric", "value"))}
<h2>Per gait cycle</h2>{_table(cycles, ("cycle", "start (s)", "end (s)", "RMSE (rad)", "RMS tau_h (N m)", "peak tau_h (N m)"))}
<h2>Gain changes</h2>{_table(gains, ("source", "gain", "old", "new"))}
<h2>Events</h2>{_table(events, ("kind", "source", "text"))}
<h2>Files</h2>{_table(files, ("kind", "file", "bytes", "sha256"))}
</body></html>"""
        p = out.with_suffix(".html")
        p.write_text(doc, encoding="utf-8")
        written.append(p)
    return written

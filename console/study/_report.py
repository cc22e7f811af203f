"""``mipexo study report DIR``: a study folder's PNGs and one self-contained HTML page.

Options default to the study file's ``[report]`` table (``x``, ``y``, ``facet``,
``curve``, ``metric``), which ``sweep`` and ``tune`` copy into ``DIR/spec.toml``.

The page embeds every picture as a data URI and carries no script, style sheet
or font from anywhere else, so it opens offline and can be mailed as one file.
"""

from __future__ import annotations

import base64
import html
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from . import _figures as F
from ._table import FIXED_COLUMNS

__all__ = ["report", "Report"]


@dataclass
class Report:
    """What ``report`` wrote."""

    html: Path
    figures: list[Path] = field(default_factory=list)
    captions: dict[str, str] = field(default_factory=dict)
    """PNG name -> measured caption."""


def _varied(rows: list[dict]) -> list[str]:
    keys = [k for k in rows[0] if k not in FIXED_COLUMNS] if rows else []
    out = []
    for k in keys:
        vals = {r[k] for r in rows if r.get(k) is not None}
        if k not in ("duration", "rate") and len(vals) >= 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            out.append(k)
    return out


def _middle(rows: list[dict], key: str) -> Any:
    vals = sorted({r[key] for r in rows if r.get(key) is not None})
    return vals[len(vals) // 2]


def report(
    study_dir: str | Path,
    *,
    x: str | None = None,
    y: str | None = None,
    facet: str | None = None,
    curve: str | None = None,
    metric: str | None = None,
    points: list[str] | None = None,
    out: str | Path | None = None,
) -> Report:
    """Draw the figures of ``study_dir`` (results.parquet and/or tune_trials.parquet) into ``out``.

    Args:
        x, y: the heatmaps' axes (default: the first two numeric varied keys other than model_error).
        facet: one heatmap panel per value of this key (default: model_error when varied).
        curve: one curve per value of this key in the model-error plot (default: one plot per
            numeric varied key, up to three).
        metric: the tracking figure of the ratio heatmap and of the curves (default rmse).
        points: point_ids whose learning curves to draw (default: the best and worst MIP
            points at the largest model error, and SAC beside the best).
        out: folder of the PNGs and of report.html (default: ``study_dir/report``).
    """
    from backend.params import ParameterError

    d = Path(study_dir)
    x, y, facet, curve, metric = _defaults(d, x=x, y=y, facet=facet, curve=curve, metric=metric)
    res, trials = d / "results.parquet", d / "tune_trials.parquet"
    if not res.exists() and not trials.exists():
        raise ParameterError("DIR", str(d), "a study folder with results.parquet (mipexo sweep) or tune_trials.parquet (mipexo tune)")
    dest = Path(out) if out else d / "report"
    dest.mkdir(parents=True, exist_ok=True)
    rep = Report(html=dest / "report.html")
    rows = pq.read_table(res).to_pylist() if res.exists() else []
    ok = [r for r in rows if r.get("error") is None]
    varied = _varied(ok)
    for k in (x, y, facet, curve):
        if k is not None and k not in varied:
            raise ParameterError("report key", k, "a numeric key the study varies: " + ", ".join(varied))
    if metric not in F.UNITS or not metric.startswith(("rmse", "tau")):
        raise ParameterError("--metric", metric, "one of rmse, rmse_steady, tau_h_rms, tau_h_rms_steady, tau_h_peak")
    axes = [k for k in varied if k != "model_error"]
    x = x or (axes[0] if axes else None)
    y = y or next((k for k in axes if k != x), None)
    facet = facet if facet is not None else ("model_error" if "model_error" in varied and "model_error" not in (x, y) else None)
    curves = [curve] if curve else axes[:3]

    def add(name: str, caption: str | None) -> None:
        if caption is not None:
            rep.figures.append(dest / name)
            rep.captions[name] = caption

    has_both = {r.get("controller") for r in ok} >= {"sac", "mip"}
    if ok and x and y:
        if has_both:
            add("heatmap_ratio.png", F.heatmap(ok, dest / "heatmap_ratio.png", x=x, y=y, metric=metric, ratio=True, facet=facet))
        tau = "tau_h_rms_steady" if metric.endswith("_steady") else "tau_h_rms"
        add("heatmap_tau_h.png", F.heatmap(ok, dest / "heatmap_tau_h.png", x=x, y=y, metric=tau, ratio=False, facet=facet))
    if ok and "model_error" in varied:
        for cv in curves or [None]:
            fixed = {k: _middle(ok, k) for k in varied if k not in ("model_error", cv)}
            name = f"model_error_{cv.split('.')[-1]}.png" if cv else "model_error.png"
            add(name, F.model_error_curves(ok, dest / name, curve=cv, metric=metric, fixed=fixed))
    if trials.exists():
        t_rows = pq.read_table(trials).to_pylist()
        obj = _tune_objective(d)
        add("pareto_tune.png", F.pareto(t_rows, dest / "pareto_tune.png", x="rmse_steady", y="objective", ylabel="objective: " + F.label(obj), title="tuning trials (aggregated over the conditions)"))
    mip = [r for r in ok if r.get("controller", "mip") == "mip"]
    if mip:
        worst_e = max(r.get("model_error", 0.0) or 0.0 for r in mip)
        sel = [r for r in mip if (r.get("model_error", 0.0) or 0.0) == worst_e]
        if "model_error" in varied:
            add("tradeoff.png", F.tradeoff(ok, dest / "tradeoff.png", keys=axes, metric=metric))
        else:
            add("pareto_sweep.png", F.pareto(sel, dest / "pareto_sweep.png", title="MIP points of the sweep"))
        if points:
            by_id = {r["point_id"]: r for r in ok}
            missing = [p for p in points if p not in by_id]
            if missing:
                raise ParameterError("--points", missing[0], "point_ids of error-free rows of results.parquet")
            picked = [(_name(by_id[p], varied), by_id[p]) for p in points]
        else:
            picked = _picked(ok, sel, varied)
        add("learning.png", F.learning_curves(picked, dest / "learning.png"))
    _write_html(rep, d, rows, ok)
    (dest / "captions.json").write_text(json.dumps(rep.captions, indent=2))
    return rep


def _defaults(d: Path, **given: str | None) -> tuple:
    """The options given, else the study file's ``[report]`` table (``DIR/spec.toml``), else None/rmse."""
    import tomllib

    from backend.params import ParameterError

    table: dict = {}
    if (d / "spec.toml").exists():
        table = tomllib.loads((d / "spec.toml").read_text()).get("report", {})
    for k in table:
        if k not in given:
            raise ParameterError(f"[report].{k}", table[k], "one of " + ", ".join(given))
    out = {k: v if v is not None else table.get(k) for k, v in given.items()}
    out["metric"] = out["metric"] or "rmse"
    return out["x"], out["y"], out["facet"], out["curve"], out["metric"]


def _tune_objective(d: Path) -> str:
    import tomllib

    if (d / "spec.toml").exists():
        return tomllib.loads((d / "spec.toml").read_text()).get("tune", {}).get("objective", "tau_h_rms")
    return "tau_h_rms"


def _name(r: dict, varied: list[str]) -> str:
    return f"{r.get('controller', 'mip')} " + ", ".join(f"{k.split('.')[-1]} {r[k]:g}" for k in varied if r.get(k) is not None)


def _picked(ok: list[dict], sel: list[dict], varied: list[str]) -> list[tuple[str, dict]]:
    """The best and worst MIP points (steady RMSE) at the worst model error, and SAC beside the best."""
    seed0 = min(r["seed"] for r in sel)
    s = [r for r in sel if r["seed"] == seed0]
    best = min(s, key=lambda r: r["rmse_steady"])
    worst = max(s, key=lambda r: r["rmse_steady"])
    out = [("best: " + _name(best, varied), best), ("worst: " + _name(worst, varied), worst)]
    match = {k: best[k] for k in varied if k != "gains.k_s"}
    sac = next((r for r in ok if r.get("controller") == "sac" and r["seed"] == seed0 and all(r.get(k) == v for k, v in match.items())), None)
    if sac is not None:
        out.append(("SAC at the best's alpha", sac))
    return out


def _write_html(rep: Report, d: Path, rows: list[dict], ok: list[dict]) -> None:
    prov = rows[0] if rows else {}
    head = (
        f"<p>{len(rows)} points, {len(rows) - len(ok)} failed; leg {html.escape(str(prov.get('leg', '?')))}, "
        f"{prov.get('duration', '?')} s per point, pilot {html.escape(str(prov.get('pilot', '?')))}, "
        f"preset {html.escape(str(prov.get('preset', '?')))}; mipexo {html.escape(str(prov.get('mipexo_version', '?')))} "
        f"at {html.escape(str(prov.get('git_rev', '?')))}.</p>"
        if rows
        else "<p>tuning study only</p>"
    )
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>study " + html.escape(d.name) + "</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}figure{margin:1.5em 0}"
        "img{max-width:100%;border:1px solid #ddd}figcaption{font-size:.9em;color:#444}</style></head><body>",
        f"<h1>Study {html.escape(d.name)}</h1>",
        head,
    ]
    for p in rep.figures:
        data = base64.b64encode(p.read_bytes()).decode()
        parts.append(f"<figure><img alt='{html.escape(p.stem)}' src='data:image/png;base64,{data}'><figcaption>{html.escape(rep.captions[p.name])}</figcaption></figure>")
    errors = sorted({r["error"] for r in rows if r.get("error")})
    if errors:
        parts.append("<h2>Errors</h2><ul>" + "".join(f"<li>{html.escape(e)}</li>" for e in errors[:20]) + "</ul>")
    parts.append("</body></html>")
    rep.html.write_text("\n".join(parts))

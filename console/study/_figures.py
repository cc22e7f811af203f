"""The pictures of a study (matplotlib, Agg: files only, never a window).

Each function takes the rows of ``results.parquet`` (or of ``tune_trials.parquet``)
as a list of dicts, draws one figure into ``path`` (PNG) and returns a short
caption with the figure's measured numbers, or None when the study has no data
for it.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["mean_by", "heatmap", "model_error_curves", "pareto", "tradeoff", "learning_curves", "UNITS", "label"]

UNITS = {
    "model_error": "model error e (J_hat = (1-e) J)",
    "gains.k_s": "k_s (N·m/rad)",
    "gains.k_d": "k_d (N·m·s/rad)",
    "gains.alpha": "alpha (1)",
    "gains.learn_gain": "learning gain L (1)",
    "gains.lam": "forgetting factor lambda (1)",
    "rmse": "RMSE theta_h - theta (rad)",
    "rmse_steady": "steady-state RMSE (rad)",
    "tau_h_rms": "RMS tau_h (N·m)",
    "tau_h_rms_steady": "steady-state RMS tau_h (N·m)",
    "tau_h_peak": "peak |tau_h| (N·m)",
}


def label(key: str) -> str:
    return UNITS.get(key, key)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def mean_by(rows: list[dict], keys: tuple[str, ...], metric: str, **where: Any) -> dict[tuple, float]:
    """{values of ``keys``: mean of ``metric``} over the error-free rows matching ``where``."""
    acc: dict[tuple, list[float]] = defaultdict(list)
    for r in rows:
        if r.get("error") is not None or r.get(metric) is None:
            continue
        if any(r.get(k) != v for k, v in where.items()):
            continue
        acc[tuple(r.get(k) for k in keys)].append(float(r[metric]))
    return {k: float(np.mean(v)) for k, v in acc.items()}


def _values(rows: list[dict], key: str) -> list:
    return sorted({r[key] for r in rows if r.get(key) is not None})


def heatmap(rows: list[dict], path: Path, *, x: str, y: str, metric: str, ratio: bool, facet: str | None) -> str | None:
    """SAC/MIP ratio of ``metric`` (``ratio``) or MIP's ``metric`` over (x, y), one panel per ``facet`` value."""
    plt = _plt()
    xs, ys = _values(rows, x), _values(rows, y)
    facets = _values(rows, facet) if facet else [None]
    if len(xs) < 2 or len(ys) < 2:
        return None
    fig, axes = plt.subplots(1, len(facets), figsize=(3.6 * len(facets) + 1.2, 3.4), squeeze=False, constrained_layout=True)
    extremes = []
    for ax, fv in zip(axes[0], facets):
        where = {facet: fv} if facet else {}
        mip = mean_by(rows, (x, y), metric, controller="mip", **where)
        sac = mean_by(rows, (x, y), metric, controller="sac", **where)
        z = np.full((len(ys), len(xs)), math.nan)
        for i, yv in enumerate(ys):
            for j, xv in enumerate(xs):
                m = mip.get((xv, yv))
                if ratio:
                    s = sac.get((xv, yv))
                    z[i, j] = s / m if (m and s is not None) else math.nan
                elif m is not None:
                    z[i, j] = m
        im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis")
        for i in range(len(ys)):
            for j in range(len(xs)):
                if math.isfinite(z[i, j]):
                    ax.text(j, i, f"{z[i, j]:.2f}" if ratio else f"{z[i, j]:.2g}", ha="center", va="center", fontsize=7, color="w")
        ax.set_xticks(range(len(xs)), [f"{v:g}" if isinstance(v, float) else str(v) for v in xs])
        ax.set_yticks(range(len(ys)), [f"{v:g}" if isinstance(v, float) else str(v) for v in ys])
        ax.set_xlabel(label(x))
        ax.set_ylabel(label(y))
        if facet:
            ax.set_title(f"{facet} = {fv:g}" if isinstance(fv, float) else f"{facet} = {fv}", fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.85)
        if np.isfinite(z).any():
            extremes.append((fv, float(np.nanmin(z)), float(np.nanmax(z))))
    what = f"SAC/MIP {metric} ratio (1)" if ratio else f"MIP {label(metric)}"
    fig.suptitle(what, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return f"{what} over {x} and {y}: " + "; ".join(
        (f"{facet} {fv:g}: " if facet else "") + f"{lo:.3g} to {hi:.3g}" for fv, lo, hi in extremes
    )


def model_error_curves(rows: list[dict], path: Path, *, curve: str, metric: str, fixed: dict[str, Any]) -> str | None:
    """``metric`` against model error, one MIP curve per value of ``curve`` (SAC dashed), others at ``fixed``."""
    plt = _plt()
    es = _values(rows, "model_error")
    if len(es) < 2:
        return None
    fig, ax = plt.subplots(figsize=(6.0, 4.0), constrained_layout=True)
    slopes = []
    for cv in _values(rows, curve) if curve else [None]:
        where = {**fixed, **({curve: cv} if curve else {})}
        mip = mean_by(rows, ("model_error",), metric, controller="mip", **where)
        pts = [(e, mip[(e,)]) for e in es if (e,) in mip]
        if len(pts) >= 2:
            ax.plot(*zip(*pts), "o-", label=f"MIP {curve} = {cv:g}" if curve else "MIP")
            slopes.append((cv, (pts[-1][1] - pts[0][1]) / (pts[-1][0] - pts[0][0]), pts[0][1], pts[-1][1]))
    sac_at = dict(fixed)
    if curve:  # SAC once, at the middle value of the curve key
        cvs = _values(rows, curve)
        sac_at[curve] = cvs[len(cvs) // 2]
    sac = mean_by(rows, ("model_error",), metric, controller="sac", **sac_at)
    pts = [(e, sac[(e,)]) for e in es if (e,) in sac]
    if len(pts) >= 2:
        ax.plot(*zip(*pts), "k--", label="SAC")
        slopes.append((f"SAC ({curve} {sac_at[curve]:g})" if curve else "SAC", (pts[-1][1] - pts[0][1]) / (pts[-1][0] - pts[0][0]), pts[0][1], pts[-1][1]))
    ax.set_xlabel(label("model_error"))
    ax.set_ylabel(label(metric))
    ax.set_title(f"{metric} against model error" + (" at " + ", ".join(f"{k} = {v:g}" for k, v in fixed.items()) if fixed else ""), fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    at = (" at " + ", ".join(f"{k} = {v:g}" for k, v in fixed.items())) if fixed else ""
    return f"dependency on the model{at}, d({metric})/de from e = {es[0]:g} to {es[-1]:g}: " + "; ".join(
        (cv if isinstance(cv, str) else f"{curve} {cv:g}" if curve else "MIP") + f": {s:.3g} ({a:.3g} -> {b:.3g})" for cv, s, a, b in slopes
    )


def _front(pts: list[tuple[float, float, Any]]) -> list[tuple[float, float, Any]]:
    front, best = [], math.inf
    for p in sorted(pts, key=lambda p: (p[0], p[1])):
        if p[1] < best:
            front.append(p)
            best = p[1]
    return front


def pareto(rows: list[dict], path: Path, *, x: str = "rmse", y: str = "tau_h_rms", title: str, ylabel: str | None = None) -> str | None:
    """Scatter of ``x`` against ``y`` (feasible filled, infeasible hollow) and the feasible Pareto front."""
    plt = _plt()
    pts = [(float(r[x]), float(r[y]), r) for r in rows if r.get(x) is not None and r.get(y) is not None]
    if len(pts) < 2:
        return None
    ok = [p for p in pts if p[2].get("feasible", True)]
    bad = [p for p in pts if not p[2].get("feasible", True)]
    front = _front(ok)
    fig, ax = plt.subplots(figsize=(6.0, 4.2), constrained_layout=True)
    if ok:
        ax.scatter([p[0] for p in ok], [p[1] for p in ok], s=14, label="feasible" if bad else "points")
    if bad:
        ax.scatter([p[0] for p in bad], [p[1] for p in bad], s=14, facecolors="none", edgecolors="r", label="infeasible")
    if front:
        ax.plot([p[0] for p in front], [p[1] for p in front], "k-", lw=1.2, label=f"Pareto front ({len(front)})")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(label(x))
    ax.set_ylabel(ylabel or label(y))
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return f"{title}: {len(pts)} points, {len(front)} on the front, {x} {front[0][0]:.3g} .. {front[-1][0]:.3g}, {y} {front[-1][1]:.3g} .. {front[0][1]:.3g}" if front else title


def tradeoff(rows: list[dict], path: Path, *, keys: list[str], metric: str) -> str | None:
    """One point per setting of ``keys`` (MIP): ``metric`` with the exact model against its growth with model error.

    x: ``metric`` at the smallest model error (tracking); y: its slope up to the
    largest model error (the dependency on the model). SAC's point is drawn for reference.
    """
    plt = _plt()
    es = _values(rows, "model_error")
    if len(es) < 2 or not keys:
        return None
    e0, e1 = es[0], es[-1]
    mip = mean_by(rows, (*keys, "model_error"), metric, controller="mip")
    pts = []
    for k, v in mip.items():
        if k[-1] == e0 and (*k[:-1], e1) in mip:
            pts.append((v, (mip[(*k[:-1], e1)] - v) / (e1 - e0), k[:-1]))
    if len(pts) < 2:
        return None
    front = _front(pts)
    fig, ax = plt.subplots(figsize=(6.4, 4.6), constrained_layout=True)
    ax.scatter([p[0] for p in pts], [p[1] for p in pts], s=16, c="tab:blue", label="MIP settings")
    ax.plot([p[0] for p in front], [p[1] for p in front], "k-", lw=1.2, label=f"Pareto front ({len(front)})")
    for p in front:
        ax.annotate(", ".join(f"{v:g}" for v in p[2]), (p[0], p[1]), fontsize=7, xytext=(3, 3), textcoords="offset points")
    sac = mean_by(rows, ("model_error",), metric, controller="sac")
    if (e0,) in sac and (e1,) in sac:
        ax.scatter([sac[(e0,)]], [(sac[(e1,)] - sac[(e0,)]) / (e1 - e0)], marker="s", c="k", label="SAC (mean over its settings)")
    ax.set_xlabel(f"{label(metric)} at model error {e0:g}")
    ax.set_ylabel(f"d({metric})/de, e = {e0:g} -> {e1:g} (rad)")
    ax.set_title("tracking against dependency on the model; labels: " + ", ".join(keys), fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    best_x, best_y = min(pts, key=lambda p: p[0]), min(pts, key=lambda p: p[1])
    worst_y = max(pts, key=lambda p: p[1])
    name = lambda p: ", ".join(f"{k} {v:g}" for k, v in zip(keys, p[2]))  # noqa: E731
    return (
        f"{len(pts)} MIP settings, {len(front)} on the front; best tracking {best_x[0]:.3g} rad at {name(best_x)} (slope {best_x[1]:.3g}); "
        f"least dependency {best_y[1]:.3g} rad per unit error at {name(best_y)} ({best_y[0]:.3g} rad exact); "
        f"most dependency {worst_y[1]:.3g} at {name(worst_y)}"
    )


def learning_curves(picked: list[tuple[str, dict]], path: Path) -> str | None:
    """Per-gait-cycle RMSE (rad) of the chosen points."""
    plt = _plt()
    picked = [(n, r) for n, r in picked if r.get("cycle_rmse")]
    if not picked:
        return None
    fig, ax = plt.subplots(figsize=(6.0, 4.0), constrained_layout=True)
    for name, r in picked:
        ax.semilogy(range(1, len(r["cycle_rmse"]) + 1), r["cycle_rmse"], "o-", ms=3, label=name)
    ax.set_xlabel("gait cycle (1)")
    ax.set_ylabel("per-cycle RMSE (rad)")
    ax.set_title("learning curves", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return "per-cycle RMSE, first -> last cycle: " + "; ".join(f"{n}: {r['cycle_rmse'][0]:.2e} -> {r['cycle_rmse'][-1]:.2e} rad" for n, r in picked)

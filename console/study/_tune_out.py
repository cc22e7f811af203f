"""What ``mipexo tune`` leaves in the study folder.

- ``tune.db``: the Optuna study (SQLite; resumable);
- ``tune_trials.parquet``: one row per finished trial: ``trial``, one column per
  tuned key, ``objective``, ``feasible``, ``c_faults``, ``c_saturation``,
  ``c_peak`` (constraints, <= 0 is met), ``rmse``, ``rmse_steady``, ``tau_h_rms``,
  ``tau_h_peak`` (aggregated over the conditions);
- ``tune_points.jsonl``: every condition's row of every trial (the evidence);
- ``best_gains.toml``: the best feasible candidate as a gains preset
  (``[gains]``: every gain; ``[overrides]``: tuned keys outside ``gains``);
- ``best_gains.evidence.json``: the study, the trial, and per condition the
  candidate's and SAC's figures.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from ._table import provenance

__all__ = ["write_outputs"]


def _trials_table(study, ts) -> pa.Table:
    from optuna.trial import TrialState

    rows = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        cons = t.user_attrs.get("constraints", [math.nan] * 3)
        row: dict[str, Any] = {"trial": t.number}
        row.update({k: float(t.params[k]) if isinstance(t.params[k], (int, float)) else t.params[k] for k in ts.params})
        row.update(objective=t.value, feasible=bool(t.user_attrs.get("feasible", False)), c_faults=cons[0], c_saturation=cons[1], c_peak=cons[2])
        row.update({m: t.user_attrs.get(m) for m in ("rmse", "rmse_steady", "tau_h_rms", "tau_h_peak")})
        rows.append(row)
    return pa.Table.from_pylist(rows)


def write_outputs(spec, ts, study, base: list[dict], base_points: list[dict], out: Path) -> tuple[dict | None, int, Path | None]:
    """Write the trials table and, when a candidate is feasible, the preset and its evidence.

    Returns (best, number of feasible trials, preset path or None).
    """
    from ._trial import gains_of

    table = _trials_table(study, ts)
    if table.num_rows:
        pq.write_table(table, out / "tune_trials.parquet")
    rows = table.to_pylist()
    feas = [r for r in rows if r["feasible"]]
    if not feas:
        return None, 0, None
    best = min(feas, key=lambda r: (r["objective"], r["trial"]))
    params = {k: best[k] for k in ts.params}
    extra = [f"{k}={v!r}" for k, v in params.items()]
    gains = gains_of([*spec.study["set"], *extra])
    others = {k: v for k, v in params.items() if not k.startswith("gains.")}
    others.update({s.partition("=")[0]: s.partition("=")[2] for s in spec.study["set"] if not s.startswith("gains.")})
    prov = provenance()
    lines = [
        f"# Gains preset written by `mipexo tune` (study {spec.name!r}, trial {best['trial']}, {prov['git_rev']}).",
        f"# Minimises the {ts.aggregate} {ts.objective} of controller {ts.controller!r} over {len(base)} conditions,",
        f"# feasible on every one (no fault, no more torque saturation than SAC, per-cycle peak |tau_h| <= {ts.peak_ratio} x SAC's).",
        "# Evidence: best_gains.evidence.json beside this file. Units: N·m/rad, N·m·s/rad, 1, 1, 1.",
        "[gains]",
        *(f"{k} = {float(v)!r}" for k, v in gains.items()),
    ]
    if others:
        lines += ["", "# settings this preset was tuned with, outside [gains] (pass them as --set)", "[overrides]"]
        lines += [f'"{k}" = {json.dumps(v)}' for k, v in others.items()]
    preset = out / "best_gains.toml"
    preset.write_text("\n".join(lines) + "\n")
    cond_rows = _best_rows(out, best["trial"])
    evidence = {
        "study": spec.name,
        "spec": {"study": spec.study, "grid": spec.grid, "random": spec.random, "tune": spec.tables.get("tune")},
        "trial": best["trial"],
        "params": params,
        "objective": {"name": ts.objective, "aggregate": ts.aggregate, "value": best["objective"]},
        "feasible_trials": len(feas),
        "completed_trials": len(rows),
        "constraints": {"c_faults": best["c_faults"], "c_saturation": best["c_saturation"], "c_peak": best["c_peak"], "peak_ratio": ts.peak_ratio},
        "conditions": [
            {"condition": p["params"], "seed": p["seed"], "candidate": _figures(c), "sac": _figures(b)}
            for p, b, c in zip(base_points, base, cond_rows or [None] * len(base))
        ],
        "provenance": prov,
        "units": {"angle": "rad", "torque": "N·m", "time": "s"},
    }
    (out / "best_gains.evidence.json").write_text(json.dumps(evidence, indent=2, default=str))
    return {"number": best["trial"], "params": params, "objective": best["objective"], "gains": gains}, len(feas), preset


def _figures(r: dict | None) -> dict | None:
    if r is None:
        return None
    keys = ("rmse", "rmse_steady", "tau_h_rms", "tau_h_peak", "fault", "saturated_ticks", "cycle_tau_h_peak", "cycle_rmse")
    return {k: r.get(k) for k in keys}


def _best_rows(out: Path, number: int) -> list[dict]:
    path = out / "tune_points.jsonl"
    if not path.exists():
        return []
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    # the last record of that trial number wins (a resumed study appends)
    keep: dict[tuple, dict] = {}
    for r in rows:
        if r["trial"] == number:
            keep[(json.dumps(r["condition"], sort_keys=True), r["seed"])] = r
    return list(keep.values())
